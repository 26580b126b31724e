"""Command-line checks shared by procrl's hydra entry points.

Hydra reports an override of a key the config does not have with its advice to append
it with ``+``, which for a typo (``netwrk.hidden_size=64``) is the wrong advice. Hydra
has no hook for that message, so the entry points check the override keys against the
composed config first and name the closest key that exists.
"""

from __future__ import annotations

import difflib
import sys
from collections.abc import Iterator, Sequence

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override, OverrideType, ValueType
from hydra.errors import HydraException, MissingConfigException
from omegaconf import DictConfig, ListConfig, OmegaConf

import procrl.schemas  # noqa: F401  (stores the typed schemas the YAML options extend)
from procrl.files import CONF_DIR

# hydra's flags that choose another config: its keys are not procrl's to check
CONFIG_FLAGS = {"--config-name", "-cn", "--config-path", "-cp", "--config-dir", "-cd"}


def _keys(node: DictConfig | ListConfig, prefix: str = "") -> Iterator[str]:
    """Every dotted key of a config (without resolving interpolations)."""
    if isinstance(node, DictConfig):
        for key in node:
            name = f"{prefix}{key}"
            yield name
            child = node._get_node(key)
            if isinstance(child, DictConfig):
                yield from _keys(child, f"{name}.")


def _exists(cfg: DictConfig, key: str) -> bool:
    node: object = cfg
    for part in key.split("."):
        # keys(), not "in": a DictConfig says a mandatory ??? key is not in it
        if isinstance(node, DictConfig) and part in node.keys():  # noqa: SIM118
            node = node._get_node(part)
        elif isinstance(node, ListConfig) and part.isdigit():
            return int(part) < len(node)
        else:
            return False
    return True


def _groups() -> set[str]:
    return {p.relative_to(CONF_DIR).as_posix() for p in CONF_DIR.rglob("*") if p.is_dir()}


def _first_value(override: Override) -> str:
    if override.value_type == ValueType.SIMPLE_CHOICE_SWEEP:
        return next(iter(override.sweep_string_iterator()))
    return override.get_value_element_as_str()


def unknown_key(config_name: str, args: Sequence[str]) -> str | None:
    """What is wrong with the first override in ``args`` that names a key the config
    does not have (with the closest key that exists) or an option a group does not have;
    None when every key exists or hydra will object to something else first."""
    if any(a.split("=")[0] in CONFIG_FLAGS for a in args):
        return None  # another config than procrl's: hydra checks it
    try:
        overrides = OverridesParser.create().parse_overrides(
            [a for a in args if "=" in a and not a.startswith("-")]
        )
    except HydraException:
        return None  # hydra reports the syntax error itself
    groups = _groups() | {"protocol"}
    choices, changes = [], []
    for override in overrides:
        key = override.key_or_group
        if key.startswith("hydra") or override.type != OverrideType.CHANGE:
            continue  # hydra's own settings, appends (+), deletions (~)
        if key in groups:
            if override.value_type in (ValueType.ELEMENT, ValueType.SIMPLE_CHOICE_SWEEP):
                choices.append(f"{key}={_first_value(override)}")
        else:
            changes.append(key)
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name, overrides=choices)
    except MissingConfigException as error:  # an unknown option of a group: name the options
        return str(error).split("\nConfig search path")[0].strip()
    except (HydraException, ValueError):  # e.g. a number given to a group: setpoint=3
        return None  # hydra reports it itself
    finally:
        GlobalHydra.instance().clear()
    for key in changes:
        if not _exists(cfg, key):
            elsewhere = _option_with(config_name, key, choices)
            if elsewhere is not None:
                chosen = _chosen(config_name, key.split(".")[0], choices)
                return (
                    f"{key!r} is a key of {elsewhere}, not of {chosen}: choose {elsewhere} "
                    "to set it"
                )
            known = [*_keys(cfg), *sorted(groups)]
            close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            return (
                f"{key!r} is not a key of the config{hint} (a key that is new to the "
                f"config needs a leading '+', e.g. +{key}=…)"
            )
    return None


def _chosen(config_name: str, group: str, choices: list[str]) -> str:
    """``group=option`` as the command line or the primary config's defaults choose it."""
    for choice in choices:
        if choice.startswith(f"{group}="):
            return choice
    defaults = OmegaConf.load(CONF_DIR / f"{config_name}.yaml").get("defaults", [])
    for entry in defaults:
        if isinstance(entry, DictConfig) and group in entry:
            return f"{group}={entry[group]}"
    return f"the {group} option chosen"


def _option_with(config_name: str, key: str, choices: list[str]) -> str | None:
    """``group=option`` of the first option of the key's group that has ``key`` (a key of
    ``setpoint=steps`` given with ``setpoint=paper``), or None."""
    group = key.split(".")[0]
    options = sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))
    others = [c for c in choices if not c.startswith(f"{group}=")]
    for option in options:
        GlobalHydra.instance().clear()
        try:
            with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
                cfg = compose(config_name, overrides=[*others, f"{group}={option}"])
        except (HydraException, ValueError):
            continue
        finally:
            GlobalHydra.instance().clear()
        if _exists(cfg, key):
            return f"{group}={option}"
    return None


def check_overrides(prog: str, config_name: str, args: Sequence[str]) -> None:
    """Exit 2 with procrl's message when an override names a key the config lacks."""
    message = unknown_key(config_name, args)
    if message is not None:
        print(f"{prog}: {message}", file=sys.stderr)
        sys.exit(2)
