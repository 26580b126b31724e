"""The check of a hydra command's overrides against its composed config, before
hydra runs: for every command of procrl and of this runtime.

Hydra reports an override of a key the config does not have with its advice to append
it with ``+``, which for a typo (``endpont=…``) is the wrong advice, and a value of the
wrong type (``period=fast``) with omegaconf's multi-line text, its ``HYDRA_FULL_ERROR``
hint and exit status 1. Hydra has no hook for either message, so the entry points
check the overrides against the composed config first: they name the closest key that
exists, the option that has the key, what replaces a key the config no longer has, or
the key and the type its schema expects, and exit 2.
"""

from __future__ import annotations

import difflib
import sys
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override, OverrideType, ValueType
from hydra.errors import HydraException, MissingConfigException
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import ConfigTypeError, ValidationError

from procrl_runtime.files import CONF_DIR

# hydra's flags that choose another config: its keys are not the command's to check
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


def _groups(conf_dir: Path) -> set[str]:
    return {p.relative_to(conf_dir).as_posix() for p in conf_dir.rglob("*") if p.is_dir()}


def _first_value(override: Override) -> str:
    if override.value_type == ValueType.SIMPLE_CHOICE_SWEEP:
        return next(iter(override.sweep_string_iterator()))
    return override.get_value_element_as_str()


# omegaconf's words for the types a schema field converts to, as a user reads them
_EXPECTED = {
    "Integer": "a whole number",
    "Float": "a number",
    "bool": "true or false",
    "ListConfig, list or tuple": "a list, e.g. [0.05]",
    "Optional": "a value (null is not allowed here)",
    "Cannot merge DictConfig": "a section: set its keys one by one, as {key}.<name>=<value>",
}


def _wrong_type(cfg: DictConfig, override: Override) -> str | None:
    """The override's value that ``cfg``'s schema refuses, with the key and what it
    expects, as hydra would meet it while merging (omegaconf's ``update``); None when
    every value fits."""
    if override.is_sweep_override() and not override.is_discrete_sweep():
        return None  # an interval: the sweeper draws the values, checked per job
    if not override.is_sweep_override():
        values, texts = [override.value()], [override.get_value_element_as_str()]
    else:
        values = list(override.sweep_iterator())
        texts = (
            list(override.sweep_string_iterator())
            if override.value_type == ValueType.SIMPLE_CHOICE_SWEEP
            else [str(v) for v in values]
        )
    for value, text in zip(values, texts, strict=True):
        try:  # into the composed config itself, as hydra merges the overrides in turn
            OmegaConf.update(cfg, override.key_or_group, value, merge=True)
        except (ValidationError, ConfigTypeError) as error:  # a wrong type; a list for a section
            reason = str(error).splitlines()[0]
            expected = next((w for k, w in _EXPECTED.items() if k in reason), None)
            what = f"expected {expected.format(key=override.key_or_group)}" if expected else reason
            return f"{override.key_or_group}={text}: {what} ({reason})"
    return None


def _chosen(config_name: str, group: str, choices: list[str], conf_dir: Path) -> str:
    """``group=option`` as the command line or the primary config's defaults choose it."""
    for choice in choices:
        if choice.startswith(f"{group}="):
            return choice
    defaults = OmegaConf.load(conf_dir / f"{config_name}.yaml").get("defaults", [])
    for entry in defaults:
        if isinstance(entry, DictConfig) and group in entry:
            return f"{group}={entry[group]}"
    return f"the {group} option chosen"


def _option_with(config_name: str, key: str, choices: list[str], conf_dir: Path) -> str | None:
    """``group=option`` of the first option of the key's group that has ``key`` (a key of
    ``setpoint=steps`` given with ``setpoint=paper``), or None."""
    group = key.split(".")[0]
    options = sorted(p.stem for p in (conf_dir / group).glob("*.yaml"))
    others = [c for c in choices if not c.startswith(f"{group}=")]
    for option in options:
        GlobalHydra.instance().clear()
        try:
            with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
                cfg = compose(config_name, overrides=[*others, f"{group}={option}"])
        except (HydraException, ValueError):
            continue
        finally:
            GlobalHydra.instance().clear()
        if _exists(cfg, key):
            return f"{group}={option}"
    return None


_PYTHON_FORMATWARNING = warnings.formatwarning


def one_line_warnings(prog: str) -> None:
    """Show a command's user warnings as ``prog: warning: message``: Python's default
    names the source line that raised it (a dataclass's ``<string>``, hydra's
    instantiate), which tells a user of the command nothing."""

    def format_warning(message, category, filename, lineno, line=None) -> str:
        if category is UserWarning:
            return f"{prog}: warning: {message}\n"
        return _PYTHON_FORMATWARNING(message, category, filename, lineno, line)

    warnings.formatwarning = format_warning


def override_problem(
    config_name: str,
    args: Sequence[str],
    conf_dir: Path = CONF_DIR,
    *,
    retired: Mapping[str, str] | None = None,
    groups: Sequence[str] = (),
    missing_option: Callable[[str], str | None] | None = None,
) -> str | None:
    """What is wrong with the first override in ``args`` that names a key the config
    does not have (with the closest key that exists), an option a group does not have,
    or a value of a type the key's schema refuses (every value of a sweep is checked);
    None when every override is sound or hydra will object to something else first.

    ``retired``: what replaces a key the config no longer has, by key; ``groups``: names
    a command reads as a group beyond the folders of ``conf_dir``; ``missing_option``:
    a message of the command's own for ``group=option`` the group lacks, or None."""
    if any(a.split("=")[0] in CONFIG_FLAGS for a in args):
        return None  # another config than procrl's: hydra checks it
    try:
        overrides = OverridesParser.create().parse_overrides(
            [a for a in args if "=" in a and not a.startswith("-")]
        )
    except HydraException:
        return None  # hydra reports the syntax error itself
    groups = _groups(conf_dir) | set(groups)
    choices, changes, values = [], [], []
    for override in overrides:
        key = override.key_or_group
        if key == "hydra.searchpath":  # where a group's options may also lie
            choices.append(override.input_line)
            continue
        if key.startswith("hydra") or override.type != OverrideType.CHANGE:
            continue  # hydra's own settings, appends (+), deletions (~)
        if key in groups:
            if override.value_type in (ValueType.ELEMENT, ValueType.SIMPLE_CHOICE_SWEEP):
                choices.append(f"{key}={_first_value(override)}")
        else:
            changes.append(key)
            values.append(override)
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
            cfg = compose(config_name, overrides=choices)
    except MissingConfigException as error:  # an unknown option of a group: name the options
        return _missing_option(error, choices, missing_option)
    except (HydraException, ValueError):  # e.g. a number given to a group: setpoint=3
        return None  # hydra reports it itself
    finally:
        GlobalHydra.instance().clear()
    for key in changes:
        if not _exists(cfg, key):
            replaced = next(
                (
                    why
                    for old, why in (retired or {}).items()
                    if key == old or key.startswith(f"{old}.")
                ),
                None,
            )
            if replaced is not None:
                return f"{key!r} is not a key of the config: {replaced}"
            elsewhere = _option_with(config_name, key, choices, conf_dir)
            if elsewhere is not None:
                chosen = _chosen(config_name, key.split(".")[0], choices, conf_dir)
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
    return next(filter(None, (_wrong_type(cfg, o) for o in values)), None)


def _missing_option(
    error: MissingConfigException,
    choices: list[str],
    own: Callable[[str], str | None] | None,
) -> str:
    """One line for hydra's several: the group, the option asked for, and the ones it has."""
    text = str(error).split("\nConfig search path")[0].strip()
    group = text.partition("Available options in '")[2].partition("'")[0]
    asked = next((c for c in choices if c.startswith(f"{group}=")), None)
    message = own(asked) if own is not None and asked is not None else None
    if message is not None:
        return message
    if not group or asked is None or not error.options:
        return " ".join(text.split())
    options = sorted(o for o in error.options if not o.endswith("_schema"))  # schemas.py's
    return f"{asked} is not an option of {group}: available options in '{group}': " + ", ".join(
        options
    )


def check_overrides(
    prog: str, config_name: str, args: Sequence[str], conf_dir: Path = CONF_DIR
) -> None:
    """Exit 2 with one line when an override names a key the config in ``conf_dir``
    lacks or gives a value of the wrong type; from here on, warnings print one line
    each (:func:`one_line_warnings`)."""
    one_line_warnings(prog)
    message = override_problem(config_name, args, conf_dir)
    if message is not None:
        print(f"{prog}: {message}", file=sys.stderr)
        sys.exit(2)
