"""Experience: the collector over the batched plant and the replay buffer it fills."""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.postprocs import MultiStep
from torchrl.data.replay_buffers import RandomSampler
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


def make_replay_buffer(*, size: int, batch_size: int) -> TensorDictReplayBuffer:
    """Uniform replay of single transitions, kept in preallocated CPU tensors."""
    if size < batch_size:
        raise ValueError(
            f"algo.buffer_size = {size} must be at least algo.batch_size = {batch_size}"
        )
    if batch_size < 1:
        raise ValueError(f"algo.batch_size must be >= 1, got {batch_size}")
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(size), sampler=RandomSampler(), batch_size=batch_size
    )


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
