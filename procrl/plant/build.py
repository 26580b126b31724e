"""The plant-side objects of a config tree: the nominal plant, its drift family, the
internal model around it and the training env, each refused with a
:class:`~procrl.config.ConfigError` that names the field."""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf, open_dict
from torchrl.envs import TransformedEnv

from procrl.config import ConfigError, EnvSettings, build
from procrl.plant.disturbances import Disturbances
from procrl.plant.env import make_env
from procrl.plant.family import PlantRandomization
from procrl.plant.setpoints import SetpointSchedule
from procrl.plant.spec import PlantSpec
from procrl.plant.structure import make_internal_model
from procrl.runtime import InternalModel


def make_plant(node: DictConfig) -> PlantSpec:
    """The nominal plant of a ``plant`` config node (its ``randomize`` ranges aside)."""
    return build(_without_family(node))


def make_randomization(node: DictConfig, plant: PlantSpec) -> PlantRandomization | None:
    """The family of ``plant.randomize`` around ``plant`` (None: the nominal plant only)."""
    ranges = OmegaConf.to_container(node, resolve=True).get("randomize")
    try:
        return PlantRandomization.from_config(ranges, plant)
    except ValueError as error:
        raise ConfigError(str(error)) from None


def make_structure(node: DictConfig, plant: PlantSpec) -> InternalModel | None:
    """The internal model of the ``structure`` config node around ``plant`` (its nominal
    model, whatever family the env draws), or None for ``structure=none``."""
    try:
        return make_internal_model(plant, build(node))
    except ValueError as error:
        raise ConfigError(str(error)) from None


def _without_family(node: DictConfig) -> DictConfig:
    if "randomize" not in node:
        return node
    copy = node.copy()
    with open_dict(copy):
        del copy["randomize"]
    return copy


def make_training_env(
    cfg: DictConfig,
    env: EnvSettings,
    plant: PlantSpec,
    setpoints: SetpointSchedule,
    *,
    seed: int,
    padding: str,
    model: InternalModel | None,
) -> TransformedEnv:
    """The training env of a config: ``env.num_envs`` copies of ``plant`` (drawn from its
    ``plant.randomize`` family), with the config's window (``state.*``), reward
    (``reward.alpha``) and disturbances (``env.*``)."""
    try:
        return make_env(
            plant,
            setpoints,
            num_envs=env.num_envs,
            d_y=cfg.state.d_y,
            d_a=cfg.state.d_a,
            alpha=list(cfg.reward.alpha),
            max_steps=env.max_steps,
            seed=seed,
            disturbances=Disturbances.from_env(env),
            randomize=make_randomization(cfg.plant, plant),
            padding=padding,
            model=model,
        )
    except ValueError as error:  # the window or alpha
        raise ConfigError(str(error)) from None
