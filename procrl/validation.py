"""Checks of the training config that no builder makes, run before any work starts.

The builders (``PlantSpec``, ``NetworkSpec``, ``make_env``, the losses…) check their own
arguments; this layer checks the scalar fields of ``train``, ``env`` and ``algo``, the
relations between fields, and warns when a set-point cannot be reached at steady state.
Every message names the field, the value and what is expected.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

from omegaconf import DictConfig

from procrl.plant import PlantSpec


def _integer(low: int) -> tuple[Callable[[object], bool], str]:
    def check(v: object) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and v >= low

    return check, f"an integer >= {low}"


def _number(low: float, *, strict: bool, high: float = math.inf) -> tuple[Callable, str]:
    def check(v: object) -> bool:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            return False
        return (v > low if strict else v >= low) and v <= high

    bound = f"> {low}" if strict else f">= {low}"
    return check, f"a finite number {bound}" + (f" and <= {high}" if high < math.inf else "")


def _boolean() -> tuple[Callable[[object], bool], str]:
    return (lambda v: isinstance(v, bool)), "true or false"


RULES: dict[str, tuple[Callable[[object], bool], str]] = {
    "seed": _integer(0),
    "train.total_frames": _integer(1),
    "train.eval_every_frames": _integer(1),
    "train.figure_every_frames": _integer(1),
    "train.checkpoint_every_frames": _integer(1),
    "train.num_threads": _integer(1),
    "train.progress": _boolean(),
    "train.baselines": _boolean(),
    "env.num_envs": _integer(1),
    "env.max_steps": _integer(1),
    "env.noise_std": _number(0.0, strict=False),
    "env.disturbance_size": _number(-math.inf, strict=True),
    "env.disturbance_time": _integer(0),
    "algo.lr_actor": _number(0.0, strict=True),
    "algo.lr_critic": _number(0.0, strict=True),
    "algo.final_lr_fraction": _number(0.0, strict=True, high=1.0),
    "algo.grad_clip": _number(0.0, strict=True),
    "algo.frames_per_batch": _integer(1),
    "algo.init_random_frames": _integer(0),
    "algo.updates_per_frame": _number(0.0, strict=False),
    "algo.batch_size": _integer(1),
    "algo.buffer_size": _integer(1),
    "algo.reward_scale": _number(0.0, strict=True),
    "algo.loss.gamma": _number(0.0, strict=True, high=0.9999),
    "algo.loss.tau": _number(0.0, strict=True, high=1.0),
}


def _get(cfg: DictConfig, path: str) -> object:
    node: object = cfg
    for part in path.split("."):
        node = node[part]
    return node


def validate(cfg: DictConfig) -> None:
    """Raise ``ValueError`` on the first field that cannot work; warn on doubtful ones."""
    for path, (check, expected) in RULES.items():
        value = _get(cfg, path)
        if not check(value):
            raise ValueError(f"{path} must be {expected}, got {value!r}")
    # frames_per_batch vs num_envs and buffer_size vs batch_size are checked by their
    # builders (make_collector, make_replay_buffer), which setup() runs before any work.
    frames_per_batch = cfg.algo.frames_per_batch
    if cfg.train.total_frames < frames_per_batch:
        raise ValueError(
            f"train.total_frames = {cfg.train.total_frames} is less than one collector batch "
            f"(algo.frames_per_batch = {frames_per_batch})"
        )


def warn_unreachable_setpoints(plant: PlantSpec, low: float, high: float) -> None:
    """Warn when a set-point needs a steady-state input beyond the actuator limits."""
    gain = plant.steady_state_gain
    if not math.isfinite(gain) or gain == 0:
        return
    reachable = sorted((gain * plant.u_min, gain * plant.u_max))
    if low < reachable[0] - 1e-9 or high > reachable[1] + 1e-9:
        warnings.warn(
            f"set-points in [{low}, {high}] but at steady state the plant reaches only "
            f"[{reachable[0]:.3g}, {reachable[1]:.3g}] with u in [{plant.u_min}, {plant.u_max}] "
            f"(gain {gain:.3g}): those set-points cannot be tracked without offset",
            stacklevel=2,
        )
