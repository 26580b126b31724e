"""The training config read once: its typed schema (:mod:`procrl.schemas`) applied to a
run folder's config too, the keys procrl no longer has (:data:`RETIRED_KEYS`,
:func:`retire`), the checked settings of ``train``, ``env`` and ``algo``, and
:func:`build`, which turns a builder's refusal into a :class:`ConfigError`.

Every message names the field, the value and what is expected.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException

from procrl.schemas import AlgoSettings, EnvSettings, TrainingConfig, TrainSettings

__all__ = [
    "RETIRED_KEYS",
    "AlgoSettings",
    "ConfigError",
    "EnvSettings",
    "Settings",
    "TrainSettings",
    "build",
    "load_run_config",
    "retire",
]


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


# Where the builders that a run's config may name (``_target_``) by another module
# live: such configs (procrl as one flat package, PlantSpec named in plant.lti) still
# resume and evaluate.
_MOVED_MODULES = {
    "procrl.plant": "procrl.plant.spec",
    "procrl.plant.lti": "procrl.plant.spec",  # PlantSpec, the one config target it held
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


# Keys the training config no longer has (a key and every key below it), with what
# replaces each: the message names the new spelling, or why there is none.
RETIRED_KEYS = {
    "recipe.hidden_size": "the recipe sets network.hidden_size: set that",
    "recipe.lr_actor": "the recipe sets algo.lr_actor: set that",
    "recipe.total_frames": "the recipe sets train.total_frames: set that",
    "exploration.annealing_frames": "the noise anneals over the run's train.total_frames",
    "algo.policy_average_warmup": (
        "the actor's average always warms its decay up (algo.policy_average=0: no average)"
    ),
    "train.num_threads": (
        "a run trains on one torch thread (two measured slower, docs/experiments.md); "
        "two runs side by side use two cores"
    ),
    "train.figure_every_frames": (
        "the tracking figure comes with every tenth evaluation (train.eval_every_frames) "
        "and the last"
    ),
    "env.disturbance_size": (
        "training steps the output at random, env.random_output_step; an evaluation's "
        "fixed step is procrl.evaluate's protocol.disturbance_size"
    ),
    "env.disturbance_time": (
        "training steps the output at random samples, env.random_output_step; an "
        "evaluation's fixed step is procrl.evaluate's protocol.disturbance_time"
    ),
    "plant.randomize.lean": (
        "a family's draws are uniform over each range of plant.randomize (a leant family "
        "measured no gain, docs/experiments.md)"
    ),
    "plant.identification": "procrl.identify writes it into the plant file it fits",
    "network.activation": (
        "the critic's layers are ReLU (tanh and SiLU measured worse, docs/experiments.md)"
    ),
}

# Keys a run's config.yaml of procrl 0.15.0 or earlier may hold that procrl no longer has
# (:func:`retire`), with the value that trains as procrl does now (None: any value does:
# the key set no more than how the run recorded itself, or its value is in another key).
_RETIRED: dict[str, object] = {
    "recipe": None,  # network.hidden_size, algo.lr_actor and train.total_frames hold it
    "train.figure_every_frames": None,
    "train.num_threads": None,  # speed, not what is learnt
    "env.disturbance_size": 0.0,
    "env.disturbance_time": None,
    "algo.policy_average_warmup": True,
    "exploration.annealing_frames": "train.total_frames",
    "plant.randomize.lean": {},
}


def retire(cfg: DictConfig) -> list[str]:
    """Remove from a run's untyped ``config.yaml`` the keys procrl no longer has; return
    those among them (``key=value``) whose value procrl does not train with: a resumed
    run would go on otherwise than it began. Its controllers evaluate as they were."""
    changed = []
    for key, value in _RETIRED.items():
        section, _, name = key.rpartition(".")
        node = OmegaConf.select(cfg, section) if section else cfg
        if not isinstance(node, DictConfig) or name not in node:
            continue
        held = OmegaConf.to_container(node, resolve=True)[name]
        if value == "train.total_frames":
            value = OmegaConf.select(cfg, "train.total_frames")
        elif key == "algo.policy_average_warmup" and not cfg.algo.get("policy_average"):
            value = held  # no average to warm up
        elif isinstance(value, dict):
            held = {k: v for k, v in (held or {}).items() if v}  # a range leant by 0: uniform
        if value is not None and held != value:
            changed.append(f"{key}={held!r}")
        node.pop(name)
    return changed


def load_run_config(path: str | Path) -> DictConfig:
    """A run folder's ``config.yaml``, its builders' names brought to today's modules, the
    keys procrl no longer has left out (:func:`retire`), typed by the training schema, as
    a composed config is.

    Raises :class:`ConfigError` naming the key when the file holds one the schema does not
    know or a value of the wrong type (a run of another procrl version)."""
    cfg = OmegaConf.load(path)
    _retarget(cfg)
    retire(cfg)
    try:
        return OmegaConf.merge(OmegaConf.structured(TrainingConfig), cfg)
    except ConfigKeyError as error:
        raise ConfigError(
            f"{path}: {error.full_key} is not a setting of procrl (the run was written by "
            "another procrl version, or its config.yaml was edited)"
        ) from None
    except OmegaConfBaseException as error:
        raise ConfigError(f"{path}: {error.full_key}: {error.msg}") from None


def _fields(cls, section: str, node: DictConfig | dict) -> dict:
    """The section's values by field name; a key added with ``+`` or removed with ``~``
    (which hydra lets past the schema) is named with the known ones."""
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
class Settings:
    """The checked ``seed``, ``train``, ``env`` and ``algo`` of a training config."""

    seed: int
    train: TrainSettings
    env: EnvSettings
    algo: AlgoSettings

    @classmethod
    def from_config(cls, cfg: DictConfig) -> Settings:
        """Check the sections and the relations between them; ``ValueError`` names the
        first field that cannot work. ``cfg`` is typed by :class:`TrainingConfig` (hydra's
        composition, or :func:`load_run_config`)."""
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
