"""The scalar sections of the training config (``train``, ``env``, ``algo``) as typed,
checked settings: the one place where their types and ranges are checked.

Every other config field is checked once by the object it becomes: ``plant.*`` by
:class:`procrl.plant.lti.PlantSpec`, ``network.*`` by :class:`procrl.rl.networks.NetworkSpec`,
``setpoint.*`` by the set-point schedule, ``state.*`` and ``reward.alpha`` by
:func:`procrl.plant.transforms.make_state_transforms`, ``exploration.*`` and ``algo.loss.*``
by their builders. Every message names the field, the value and what is expected.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, ListConfig, OmegaConf


class ConfigError(ValueError):
    """A configuration value that cannot work; raised before any training starts."""


def build(node: DictConfig, *args: object) -> object:
    """``hydra.utils.instantiate`` of a config node (called with ``args`` when it is
    partial) that reports the builder's own ``ValueError`` as a :class:`ConfigError`."""
    try:
        built = instantiate(node, _convert_="all")
        return built(*args) if args else built
    except InstantiationException as error:
        raise ConfigError(str(error.__cause__ or error)) from None
    except ValueError as error:  # raised by the partial's call
        raise ConfigError(str(error)) from None


# Where the builders a run's config names (``_target_``) live now, for run folders
# written when procrl was one flat package: their configs still resume and evaluate.
_MOVED_MODULES = {
    "procrl.plant": "procrl.plant.lti",
    "procrl.setpoints": "procrl.plant.setpoints",
    "procrl.structure": "procrl.plant.structure",
    "procrl.networks": "procrl.rl.networks",
    "procrl.agents": "procrl.rl.agents",
    "procrl.losses": "procrl.rl.losses",
}


def _moved(target: str) -> str:
    module, _, name = target.rpartition(".")
    return f"{_MOVED_MODULES[module]}.{name}" if module in _MOVED_MODULES else target


def _retarget(node: object) -> None:
    if isinstance(node, DictConfig):
        for key in node:
            child = node._get_node(key)
            if key == "_target_" and isinstance(node[key], str):
                node[key] = _moved(node[key])
            elif isinstance(child, DictConfig | ListConfig):
                _retarget(child)
    elif isinstance(node, ListConfig):
        for index in range(len(node)):
            _retarget(node._get_node(index))


def load_run_config(path: str | Path) -> DictConfig:
    """A run folder's ``config.yaml``, its builders' names brought to today's modules."""
    cfg = OmegaConf.load(path)
    _retarget(cfg)
    return cfg


def _check(
    section: str, name: str, value: object, kind: type, low: float = 0, *, strict: bool = False
) -> None:
    """Raise ``ValueError`` unless ``value`` is a ``kind`` (bool, int or float) ``>= low``
    (``> low`` with ``strict``)."""
    field = f"{section}.{name}"
    if kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{field} must be true or false, got {value!r}")
        return
    if kind is int:
        ok, expected = isinstance(value, int) and not isinstance(value, bool), "an integer"
    else:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        ok, expected = ok and math.isfinite(value), "a finite number"
    if not ok or not (value > low if strict else value >= low):
        bound = "" if low == -math.inf else f" {'>' if strict else '>='} {low}"
        raise ValueError(f"{field} must be {expected}{bound}, got {value!r}")


def _fields(cls, section: str, node: DictConfig | dict) -> dict:
    """The section's values by field name; an unknown key names the known ones."""
    values = OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node
    known = {f.name for f in dataclasses.fields(cls)}
    missing = sorted(known - set(values))
    if missing:
        raise ValueError(f"{section}.{missing[0]} is missing from the config")
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(
            f"{section}.{unknown[0]} is not a setting of procrl (the {section} section holds "
            f"{', '.join(sorted(known))})"
        )
    return values


@dataclass(frozen=True)
class TrainSettings:
    """The ``train`` section: budget, evaluation and checkpoint cadence, output."""

    total_frames: int  # collected frames (plant steps over all copies)
    eval_every_frames: int  # greedy evaluation on validation and test
    figure_every_frames: int  # ... with the tracking figure in TensorBoard
    checkpoint_every_frames: int
    num_threads: int  # torch threads
    progress: bool  # tqdm progress bar
    baselines: bool  # at the end: the shipped controller vs tuned PI and optimum

    def __post_init__(self) -> None:
        for name in (
            "total_frames",
            "eval_every_frames",
            "figure_every_frames",
            "checkpoint_every_frames",
            "num_threads",
        ):
            _check("train", name, getattr(self, name), int, 1)
        for name in ("progress", "baselines"):
            _check("train", name, getattr(self, name), bool, 0)


@dataclass(frozen=True)
class EnvSettings:
    """The ``env`` section: plant copies, episode length, measurement noise, disturbance."""

    num_envs: int  # plant copies stepped together
    max_steps: int  # episode length T [samples]
    noise_std: float  # Gaussian noise on the measured y [y unit]
    disturbance_size: float  # step output disturbance [y unit]
    disturbance_time: int  # sample at which it steps in
    random_output_step: float  # per episode, a step in [-s, s] at a random sample [y unit]
    random_input_step: float  # the same on the applied input [u unit]

    def __post_init__(self) -> None:
        _check("env", "num_envs", self.num_envs, int, 1)
        _check("env", "max_steps", self.max_steps, int, 1)
        _check("env", "noise_std", self.noise_std, float, 0.0)
        _check("env", "disturbance_size", self.disturbance_size, float, -math.inf)
        _check("env", "disturbance_time", self.disturbance_time, int, 0)
        _check("env", "random_output_step", self.random_output_step, float, 0.0)
        _check("env", "random_input_step", self.random_input_step, float, 0.0)


@dataclass(frozen=True)
class AlgoSettings:
    """The ``algo`` section's scalars (``algo.loss`` is the loss builder's own)."""

    lr_actor: float
    lr_critic: float
    grad_clip: float  # max gradient norm per network
    frames_per_batch: int  # collected per iteration, all plant copies together
    init_random_frames: int  # uniform random inputs before the policy acts
    updates_per_frame: float  # gradient updates per collected frame
    batch_size: int  # transitions per update
    buffer_size: int  # replay capacity [transitions]
    reward_scale: float  # rewards are stored multiplied by this
    policy_average: float  # EMA decay of the evaluated and shipped actor (0: off)
    policy_average_warmup: bool  # decay min(d, (1 + n) / (10 + n)) after n updates

    def __post_init__(self) -> None:
        for name in ("lr_actor", "lr_critic", "grad_clip", "reward_scale"):
            _check("algo", name, getattr(self, name), float, 0.0, strict=True)
        for name in ("frames_per_batch", "batch_size", "buffer_size"):
            _check("algo", name, getattr(self, name), int, 1)
        _check("algo", "init_random_frames", self.init_random_frames, int, 0)
        _check("algo", "updates_per_frame", self.updates_per_frame, float, 0.0)
        _check("algo", "policy_average", self.policy_average, float, 0.0)
        if self.policy_average >= 1:
            raise ValueError(
                f"algo.policy_average must be a number in [0, 1), got {self.policy_average!r}"
            )
        _check("algo", "policy_average_warmup", self.policy_average_warmup, bool, 0)
        if self.buffer_size < self.batch_size:
            raise ValueError(
                f"algo.buffer_size = {self.buffer_size} must be at least algo.batch_size = "
                f"{self.batch_size}"
            )


@dataclass(frozen=True)
class Settings:
    """The checked ``seed``, ``train``, ``env`` and ``algo`` of a training config."""

    seed: int
    train: TrainSettings
    env: EnvSettings
    algo: AlgoSettings

    @classmethod
    def from_config(cls, cfg: DictConfig) -> Settings:
        """Check the sections and the relations between them; ``ValueError`` names the
        first field that cannot work."""
        if isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int) or cfg.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {cfg.seed!r}")
        algo = OmegaConf.to_container(cfg.algo, resolve=True)
        algo.pop("loss", None)
        settings = cls(
            seed=cfg.seed,
            train=TrainSettings(**_fields(TrainSettings, "train", cfg.train)),
            env=EnvSettings(**_fields(EnvSettings, "env", cfg.env)),
            algo=AlgoSettings(**_fields(AlgoSettings, "algo", algo)),
        )
        settings.check_relations()
        return settings

    def check_relations(self) -> None:
        batch = self.algo.frames_per_batch
        if self.train.total_frames < batch:
            raise ValueError(
                f"train.total_frames = {self.train.total_frames} is less than one collector "
                f"batch (algo.frames_per_batch = {batch})"
            )
        if batch % self.env.num_envs:
            raise ValueError(
                f"algo.frames_per_batch = {batch} must be a multiple of env.num_envs = "
                f"{self.env.num_envs} (each collector batch steps every plant copy the same "
                "number of times)"
            )
