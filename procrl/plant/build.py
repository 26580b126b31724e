"""The plant-side objects of a config tree: the nominal plant, its drift family and the
internal model around it, each refused with a :class:`~procrl.config.ConfigError`
that names the field."""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf, open_dict

from procrl.config import ConfigError, build
from procrl.plant.family import PlantRandomization
from procrl.plant.lti import PlantSpec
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
