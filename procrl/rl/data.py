"""Experience: the collector over the batched plant and the replay buffer it fills."""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers import RandomSampler
from torchrl.envs import EnvBase

from procrl.plant.process import PLANT_KEY
from procrl.plant.transforms import policy_keys

_STEP_KEYS = ("action",)
_NEXT_KEYS = ("reward", "done", "terminated", "truncated")


def make_collector(
    env: EnvBase,
    policy: TensorDictModuleBase,
    *,
    frames_per_batch: int,
    total_frames: int,
    init_random_frames: int = 0,
) -> Collector:
    """Steps all plant copies together; the first ``init_random_frames`` use random inputs."""
    # frames_per_batch is a multiple of the env's batch (checked by procrl.config)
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
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(size), sampler=RandomSampler(), batch_size=batch_size
    )


PAPER_REWARD_SCALE = 0.1  # the paper plant's, on its set-points 0 … 5
PAPER_SETPOINT_SPAN = 5.0


def reward_scale(given: float | None, plant, setpoints) -> float:
    """``algo.reward_scale``, or for ``null`` the paper's :data:`PAPER_REWARD_SCALE` on
    its set-points' span of :data:`PAPER_SETPOINT_SPAN` carried to this plant's span,
    ``0.5 / (high - low)``: the reward is the tracking error in the output's own units,
    so the critic's ``Q`` is then as large against the span as on the paper plant,
    whatever the units (an identified process trained for 46.6 … 53.1 gets 0.077, one for
    11.7 … 84.6 gets 0.0068). A plant whose reward is already in its own scales
    (``plant.y_scale``: the column, the reactor) and set-points without a range keep the
    paper's."""
    if given is not None:
        return float(given)
    low, high = getattr(setpoints, "low", None), getattr(setpoints, "high", None)
    if getattr(plant, "y_scale", None) is not None or low is None or high is None:
        return PAPER_REWARD_SCALE
    span = float(high) - float(low)
    return PAPER_REWARD_SCALE * PAPER_SETPOINT_SPAN / span if span > 0 else PAPER_REWARD_SCALE


def transitions(batch: TensorDictBase, d_a: int, reward_scale: float = 1.0) -> TensorDictBase:
    """The entries of a collected batch that the losses read, flattened to transitions
    (with each copy's ``plant_parameters`` where the env observes them, for an
    asymmetric critic).

    The stored reward is multiplied by ``reward_scale`` (the critic then learns ``Q`` in
    smaller units; the ordering of policies is unchanged).
    """
    keys = policy_keys(d_a) + ([PLANT_KEY] if PLANT_KEY in batch.keys() else [])  # noqa: SIM118
    selected = batch.select(*keys, *_STEP_KEYS, *(("next", k) for k in (*keys, *_NEXT_KEYS)))
    if reward_scale != 1.0:
        selected["next", "reward"] = selected["next", "reward"] * reward_scale
    return selected.reshape(-1)
