"""The interface every reference controller has, and the rollout that scores it.

Every baseline (:mod:`procrl.baselines.pi`, :mod:`procrl.baselines.optimum`) has the
:class:`procrl.Controller` interface (``reset()``, then ``step(y=…, setpoint=…) -> u``)
and runs through the very env, reward and metrics of the RL controller with
:func:`rollout_controllers`. Time convention: at step ``t`` the controller sees ``y_t``
and ``sp_t`` and chooses ``u_t``; the reward ``r_t = -(|sp_t - y_{t+1}| + ||Δu_t||_Q)``
scores the output after the move.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, StepCounter
from tqdm import tqdm

from procrl_runtime import operating_point_of

# The names of the controllers in every comparison's tables and figures.
RL, PI, OPTIMUM = "procrl", "PI (tuned)", "optimum (knows the plant)"


class SetpointController(Protocol):
    """What :func:`rollout_controllers` drives: one object per plant copy."""

    def reset(self) -> None: ...

    def step(self, *, y: float, setpoint: float) -> float: ...


def _episode_length(env: EnvBase) -> int:
    """``T``: the ``StepCounter`` limit, else the plant's ``horizon``."""
    transforms = getattr(env, "transform", ())
    for transform in transforms if hasattr(transforms, "__iter__") else [transforms]:
        if isinstance(transform, StepCounter):
            return int(transform.max_steps)
    horizon = getattr(getattr(env, "base_env", env), "horizon", None)
    if horizon is None:
        raise ValueError(f"cannot tell the episode length of {type(env).__name__}")
    return int(horizon)


def rollout_controllers(
    env: EnvBase, controllers: Sequence[SetpointController], *, progress: str | None = None
) -> TensorDictBase:
    """One full episode of ``env`` with ``controllers[i]`` driving plant copy ``i``.

    Parameters
    ----------
    env : EnvBase
        A batched procrl env of batch ``[copies]`` (e.g. from ``make_eval_env``).
    controllers : sequence of controller objects, length ``copies``
        Each with ``reset()`` and ``step(*, y, setpoint) -> u`` [u unit]; reset first.
        With one output and one input they take and return numbers, otherwise arrays.
        One with an ``operating_point`` (a controller file of an identified plant) is
        driven in the plant's units, the env's deviations moved by that point.
    progress : str or None
        The label of a bar of the episode's steps on stderr, shown when stderr is a
        terminal (for controllers that take seconds, as the optimum does); None: no bar.

    Returns
    -------
    TensorDictBase
        ``[copies, T]``, as ``env.rollout(T, policy, break_when_any_done=False)``, so
        :func:`procrl.plant.metrics.episode_metrics` reads it unchanged.
    """
    copies = env.batch_size[0] if env.batch_size else 1
    if len(controllers) != copies or len(env.batch_size) != 1:
        raise ValueError(
            f"controllers: need one per env copy (batch {list(env.batch_size)}), "
            f"got {len(controllers)}"
        )
    for controller in controllers:
        controller.reset()
    # a controller that speaks a plant's units gets them; the env runs in deviations
    points = [operating_point_of(controller) for controller in controllers]
    action_shape = env.action_spec.shape

    scalar = env.observation_spec["y"].shape[-1] == 1 and action_shape[-1] == 1

    def policy(tensordict: TensorDictBase) -> TensorDictBase:
        if scalar:  # one output, one input: numbers, as a SISO controller takes them
            y = tensordict["y"].reshape(copies).tolist()
            setpoint = tensordict["setpoint"].reshape(copies).tolist()
        else:  # one array per copy
            y = list(tensordict["y"].reshape(copies, -1).double().numpy())
            setpoint = list(tensordict["setpoint"].reshape(copies, -1).double().numpy())
        pairs = zip(controllers, points, y, setpoint, strict=True)
        actions = [
            c.step(y=y_t + p.y, setpoint=sp_t + p.y) - p.u if p else c.step(y=y_t, setpoint=sp_t)
            for c, p, y_t, sp_t in pairs
        ]
        action = torch.as_tensor(np.asarray(actions, dtype=np.float32))
        tensordict["action"] = action.reshape(action_shape)
        return tensordict

    steps = _episode_length(env)
    if progress is None:  # PI tuning calls this hundreds of times: no bar, no wrapper
        with torch.no_grad():
            return env.rollout(steps, policy, break_when_any_done=False)
    bar = tqdm(total=steps, desc=progress, unit="step", disable=None)  # on a terminal

    def counted(tensordict: TensorDictBase) -> TensorDictBase:
        bar.update()
        return policy(tensordict)

    with torch.no_grad(), bar:
        return env.rollout(steps, counted, break_when_any_done=False)
