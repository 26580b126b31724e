"""Experience: the collector over the batched plant and the replay buffer it fills."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.postprocs import MultiStep
from torchrl.data.replay_buffers import RandomSampler, Sampler
from torchrl.envs import EnvBase

from procrl.transforms import policy_keys

_STEP_KEYS = ("action",)
_NEXT_KEYS = ("reward", "done", "terminated", "truncated")
_STEPS_KEY = "steps_to_next_obs"  # written by MultiStep, read by the TD(0) estimator


def make_collector(
    env: EnvBase,
    policy: TensorDictModuleBase,
    *,
    frames_per_batch: int,
    total_frames: int,
    init_random_frames: int = 0,
) -> Collector:
    """Steps all plant copies together; the first ``init_random_frames`` use random inputs."""
    for name, value in (("frames_per_batch", frames_per_batch), ("total_frames", total_frames)):
        if value < 1:
            raise ValueError(f"algo.{name} must be >= 1, got {value}")
    num_envs = env.batch_size.numel()
    if frames_per_batch % num_envs:
        raise ValueError(
            f"algo.frames_per_batch = {frames_per_batch} must be a multiple of env.num_envs = "
            f"{num_envs} (each collector batch steps every plant copy the same number of times)"
        )
    return Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        init_random_frames=init_random_frames,
        # The window is rebuilt by the env's transforms; the policy carries no recurrent
        # state, so no policy transform (InitTracker, primers) is needed.
        auto_register_policy_transforms=False,
        trust_policy=True,
    )


class PrioritizedSampler(Sampler):
    """Proportional prioritized replay (Schaul et al. 2016) over a plain priority tensor.

    TorchRL's own ``PrioritizedSampler`` keeps its sum tree in a C++ extension that the
    torchrl 0.15 wheel builds against another torch ABI: with torch 2.13 it cannot be
    constructed (``SumSegmentTreeFp32 is not available``). This one draws with
    ``torch.multinomial`` over all stored priorities, O(N) per batch instead of
    O(log N): over the 40 000–60 000 transitions of a procrl run, well under a millisecond.

    Transition ``i`` is drawn with probability ``P(i) ∝ p_i``, ``p_i = (|δ_i| + eps) **
    alpha`` with ``δ_i`` the ``td_error`` its last replay wrote (the squared TD error, for
    TorchRL's DDPG and TD3 losses), and weighted by ``(N P(i)) ** -beta / max``; new
    transitions get the largest priority seen so far.
    """

    def __init__(self, max_capacity: int, alpha: float, beta: float, eps: float = 1e-6):
        self._priority = torch.zeros(max_capacity)
        self._alpha, self._beta, self._eps = alpha, beta, eps
        self._max_priority = 1.0

    def extend(self, index: torch.Tensor) -> None:
        self._priority[torch.as_tensor(index)] = self._max_priority

    def add(self, index: int) -> None:
        self._priority[index] = self._max_priority

    def sample(self, storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        priority = self._priority[: len(storage)]
        index = torch.multinomial(priority, batch_size, replacement=True)
        probability = priority[index] / priority.sum()
        weight = (len(storage) * probability) ** -self._beta
        return index, {"priority_weight": weight / weight.max()}

    def update_priority(self, index, priority, *, storage=None) -> None:
        value = (priority.detach().abs().reshape(-1) + self._eps) ** self._alpha
        self._priority[index] = value
        self._max_priority = max(self._max_priority, float(value.max()))

    def state_dict(self) -> dict:
        return {"priority": self._priority.clone(), "max_priority": self._max_priority}

    def load_state_dict(self, state_dict: dict) -> None:
        self._priority.copy_(state_dict["priority"])
        self._max_priority = float(state_dict["max_priority"])

    def _empty(self) -> None:
        self._priority.zero_()
        self._max_priority = 1.0

    def dumps(self, path) -> None:  # ReplayBuffer.dumps hands it <path>/sampler, not created
        Path(path).mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), Path(path) / "prioritized_sampler.pt")

    def loads(self, path) -> None:
        self.load_state_dict(torch.load(Path(path) / "prioritized_sampler.pt"))


def make_replay_buffer(
    *, size: int, batch_size: int, priority_alpha: float = 0.0, priority_beta: float = 0.4
) -> TensorDictReplayBuffer:
    """Replay of single transitions, kept in preallocated CPU tensors.

    ``priority_alpha`` 0 samples uniformly. Above 0, :class:`PrioritizedSampler`
    draws transition ``i`` with probability ``∝ p_i ** alpha``, ``p_i`` its last squared
    TD error (the losses write it to ``"td_error"``; the update hands it back with
    ``update_priority``), and the losses weight it by ``(N P(i)) ** -beta``.
    The set-point transient is the first ~10 of 200 samples of an episode, and its TD
    errors are the largest: prioritising replays it more often.
    """
    if size < batch_size:
        raise ValueError(
            f"algo.buffer_size = {size} must be at least algo.batch_size = {batch_size}"
        )
    if batch_size < 1:
        raise ValueError(f"algo.batch_size must be >= 1, got {batch_size}")
    if not 0 <= priority_alpha <= 1:
        raise ValueError(f"algo.priority_alpha must be in [0, 1], got {priority_alpha}")
    if not 0 <= priority_beta <= 1:
        raise ValueError(f"algo.priority_beta must be in [0, 1], got {priority_beta}")
    sampler = (
        PrioritizedSampler(size, alpha=priority_alpha, beta=priority_beta)
        if priority_alpha > 0
        else RandomSampler()
    )
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(size),
        sampler=sampler,
        priority_key="td_error",  # what TorchRL's DDPG/TD3 losses write
        batch_size=batch_size,
    )


def update_samples(buffer: TensorDictReplayBuffer, count: int) -> Iterator[TensorDictBase]:
    """The replay samples of ``count`` updates on a buffer that does not change meanwhile.

    Uniform replay draws them as one sample of ``count × batch_size`` transitions, split
    in order, with one gather from the storage instead of ``count``: 0.03 against 0.17 ms
    an update here. TorchRL's ``RandomSampler`` calls ``torch.randint``, which draws
    serially from the generator, so these are the indices of ``count`` calls of
    ``buffer.sample()`` in a row (tested). DDPG's updates draw no random numbers, so its
    training is bit for bit what sampling per update gives; TD3's target smoothing
    draws noise at each update, so there the indices and the noise come from other
    places of the same stream (the same distribution). A prioritized sampler's
    priorities change at every update, so its samples are drawn one at a time.
    """
    if isinstance(buffer.sampler, PrioritizedSampler):
        for _ in range(count):
            yield buffer.sample()
    elif count > 0:
        with warnings.catch_warnings():  # "conflicting batch_sizes": one draw on purpose
            warnings.filterwarnings("ignore", message="Got conflicting batch_sizes")
            drawn = buffer.sample(count * buffer.batch_size)
        yield from drawn.split(buffer.batch_size)


def make_multistep(n_steps: int, gamma: float) -> MultiStep | None:
    """``n``-step returns: each stored transition carries the discounted sum of the next
    ``n`` rewards and the state ``n`` steps on (fewer at an episode's or a batch's end);
    TorchRL's TD(0) estimator then discounts the bootstrap by ``gamma ** n``. ``n = 1``
    is plain TD(0) (None: nothing to do). ``MultiStep`` leaves ``terminated`` unshifted;
    procrl's episodes are only ever truncated (bootstrapped), so that is exact here."""
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
        raise ValueError(f"algo.n_steps must be an integer >= 1, got {n_steps!r}")
    return MultiStep(gamma=gamma, n_steps=n_steps) if n_steps > 1 else None


def transitions(batch: TensorDictBase, d_a: int, reward_scale: float = 1.0) -> TensorDictBase:
    """The entries of a collected batch that the losses read, flattened to transitions.

    The stored reward is multiplied by ``reward_scale`` (the critic then learns ``Q`` in
    smaller units; the ordering of policies is unchanged).
    """
    keys = policy_keys(d_a)
    n_step = _STEPS_KEY in batch.keys()  # noqa: SIM118 (a TensorDict, not a dict)
    step_keys = (*_STEP_KEYS, _STEPS_KEY) if n_step else _STEP_KEYS
    selected = batch.select(*keys, *step_keys, *(("next", k) for k in (*keys, *_NEXT_KEYS)))
    if reward_scale != 1.0:
        selected["next", "reward"] = selected["next", "reward"] * reward_scale
    return selected.reshape(-1)
