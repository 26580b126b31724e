"""Command-line checks shared by procrl's hydra entry points.

Hydra reports an override of a key the config does not have with its advice to append
it with ``+``, which for a typo (``netwrk.hidden_size=64``) is the wrong advice, and a
value of the wrong type (``state.d_y=two``) with omegaconf's multi-line text, its
``HYDRA_FULL_ERROR`` hint and exit status 1. Hydra has no hook for either message, so
the entry points check the overrides against the composed config first: they name the
closest key that exists, the option that has the key, what replaces a key the config no
longer has, or the key and the type its schema expects, and exit 2.
"""

from __future__ import annotations

import difflib
import shutil
import sys
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override, OverrideType, ValueType
from hydra.errors import HydraException, MissingConfigException
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import ConfigTypeError, ValidationError

import procrl.schemas  # noqa: F401  (stores the typed schemas the YAML options extend)
from procrl.config import RETIRED_KEYS
from procrl.files import CONF_DIR

# hydra's flags that choose another config: its keys are not procrl's to check
CONFIG_FLAGS = {"--config-name", "-cn", "--config-path", "-cp", "--config-dir", "-cd"}
IDENTIFIED = "identified"  # the plant option procrl.identify writes
# the groups a plant file's own set-points and structure settings lie in, beside plant/
# (conf/config.yaml: optional plant_setpoints: ${plant}, plant_structure: ${plant}_${structure})
SETPOINTS, STRUCTURES = "plant_setpoints", "plant_structure"
PLANT_FILE_SUFFIXES = (".yaml", ".yml")
FULL_STRUCTURE = "internal_model_full"  # the structure option with every key of the structure


class PlantFileError(ValueError):
    """A ``plant=<file>`` argument that names no readable plant file."""


def plant_file_arguments(args: Sequence[str], *, structure: bool = False) -> list[str]:
    """``args`` with ``plant=<path>.yaml`` (or a sweep, ``-m plant=a.yaml,b.yaml``) spelt
    as hydra takes a plant option from a file: ``hydra.searchpath=['file://<root>']
    plant=<name>`` for ``<root>/plant/<name>.yaml``, where procrl.identify writes it with
    its set-points in ``<root>/plant_setpoints/`` and its structure's settings in
    ``<root>/plant_structure/``. The file's folder is searched before any other.

    Hydra loads a group's options from search-path folders only, and has no override for
    a single file. A file it cannot take as it lies (outside a ``plant/`` folder, ending
    ``.yml``, named as one of procrl's own plants, or one of several named alike) is
    copied, with the files beside it, into a temporary folder under a name of its own
    (the run's ``.hydra/config.yaml`` keeps what it held). ``structure``: the config reads
    the plant file's structure settings too (:func:`_check_structure`).
    """
    out, roots, at = [], [], None
    for arg in args:
        key, _, value = arg.partition("=")
        # a sweep's files, unless the whole value names one (a comma in its path)
        files = [value] if Path(value).expanduser().is_file() else value.split(",")
        if key != "plant" or not all(f.endswith(PLANT_FILE_SUFFIXES) for f in files):
            out.append(arg)
            continue
        names = []
        for count, file in enumerate(files):
            path = Path(file).expanduser()
            if not path.is_file():
                raise PlantFileError(
                    f"plant={file}: no such file; give the plant file procrl.identify wrote "
                    f"(<its out>/plant/{IDENTIFIED}.yaml) or a plant option's name"
                )
            if structure:
                _check_structure(path)
            root, name = _plant_root(path.resolve(), count if len(files) > 1 else None)
            roots.append(root)
            names.append(name)
        at = len(out) if at is None else at
        out.append(f"plant={','.join(names)}")
    if not roots:
        return out
    paths = [f"'file://{root}'" for root in dict.fromkeys(roots)]  # quoted: any path
    for i, arg in enumerate(out):
        if arg.startswith("hydra.searchpath="):
            given = arg.partition("=")[2].strip().removeprefix("[").removesuffix("]")
            out[i] = "hydra.searchpath=[" + ",".join([*paths, *filter(None, [given])]) + "]"
            return out
    # beside the plant: hydra's flags (--cfg job) may follow the overrides
    return [*out[:at], f"hydra.searchpath=[{','.join(paths)}]", *out[at:]]


def _check_structure(path: Path) -> None:
    """Refuse a plant file's structure settings written for ``structure=internal_model``
    alone (procrl.identify's before 0.16.0): they set a key beyond that option's without
    naming the schema that has it, and ``structure=internal_model_full`` has none."""
    own = path.parent.parent / STRUCTURES / f"{path.stem}_internal_model.yaml"
    full = own.with_name(f"{path.stem}_{FULL_STRUCTURE}.yaml")
    if path.parent.name == "plant" and own.is_file() and not full.is_file():
        raise PlantFileError(
            f"{own} is the structure settings of an earlier procrl.identify: run "
            f"procrl.identify again (it writes them for structure=internal_model and "
            f"structure={FULL_STRUCTURE}, each naming the schema of every structure key)"
        )


def _plant_root(path: Path, index: int | None) -> tuple[Path, str]:
    """The search-path folder and the option name of the plant file at ``path``: its own
    ``plant/`` folder's parent, or a temporary copy (with the files beside it)."""
    own = {p.stem for p in (CONF_DIR / "plant").glob("*.yaml")}
    if (
        path.parent.name == "plant"
        and path.suffix == ".yaml"
        and path.stem not in own
        and index is None
    ):
        return path.parent.parent, path.stem
    name = f"{path.stem}_{index}" if index is not None else path.stem
    if name in own:
        name = f"{name}_file"
    root = Path(tempfile.mkdtemp(prefix="procrl-plant-"))
    companions = {"plant": path}
    if path.parent.name == "plant":
        beside = path.parent.parent
        companions[SETPOINTS] = beside / SETPOINTS / f"{path.stem}.yaml"
        for structure in (beside / STRUCTURES).glob(f"{path.stem}_*.yaml"):
            kind = structure.stem.removeprefix(f"{path.stem}_")
            companions[(STRUCTURES, kind)] = structure
    for group, source in companions.items():
        if not source.is_file():
            continue
        folder, target = (
            (group, name) if isinstance(group, str) else (group[0], f"{name}_{group[1]}")
        )
        (root / folder).mkdir(exist_ok=True)
        shutil.copyfile(source, root / folder / f"{target}.yaml")
    return root, name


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


def override_problem(config_name: str, args: Sequence[str]) -> str | None:
    """What is wrong with the first override in ``args`` that names a key the config
    does not have (with the closest key that exists), an option a group does not have,
    or a value of a type the key's schema refuses (every value of a sweep is checked);
    None when every override is sound or hydra will object to something else first."""
    if any(a.split("=")[0] in CONFIG_FLAGS for a in args):
        return None  # another config than procrl's: hydra checks it
    try:
        overrides = OverridesParser.create().parse_overrides(
            [a for a in args if "=" in a and not a.startswith("-")]
        )
    except HydraException:
        return None  # hydra reports the syntax error itself
    groups = _groups() | {"protocol"}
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
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name, overrides=choices)
    except MissingConfigException as error:  # an unknown option of a group: name the options
        return _missing_option(error, choices)
    except (HydraException, ValueError):  # e.g. a number given to a group: setpoint=3
        return None  # hydra reports it itself
    finally:
        GlobalHydra.instance().clear()
    for key in changes:
        if not _exists(cfg, key):
            retired = _retired(key)
            if retired is not None:
                return f"{key!r} is not a key of the config: {retired}"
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
    return next(filter(None, (_wrong_type(cfg, o) for o in values)), None)


def _retired(key: str) -> str | None:
    """What replaces a key the config no longer has (:data:`RETIRED_KEYS`), or None."""
    return next(
        (why for old, why in RETIRED_KEYS.items() if key == old or key.startswith(f"{old}.")),
        None,
    )


def _missing_option(error: MissingConfigException, choices: list[str]) -> str:
    """One line for hydra's several: the group, the option asked for, and the ones it has."""
    text = str(error).split("\nConfig search path")[0].strip()
    group = text.partition("Available options in '")[2].partition("'")[0]
    asked = next((c for c in choices if c.startswith(f"{group}=")), None)
    if asked == f"plant={IDENTIFIED}":
        newest = sorted(Path("outputs/identify").glob(f"*/*/plant/{IDENTIFIED}.yaml"))
        example = str(newest[-1]) if newest else f"<identify's out>/plant/{IDENTIFIED}.yaml"
        return (
            f"plant={IDENTIFIED} is the file procrl.identify wrote: give its path, "
            f"plant={example} (procrl.identify prints the whole command)"
        )
    if not group or asked is None or not error.options:
        return " ".join(text.split())
    options = sorted(o for o in error.options if not o.endswith("_schema"))  # schemas.py's
    return f"{asked} is not an option of {group}: available options in '{group}': " + ", ".join(
        options
    )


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


def _reads(config_name: str, group: str) -> bool:
    """Whether the primary config's defaults list names ``group`` (plant_structure:
    procrl.train's, not procrl.plant_server's)."""
    defaults = OmegaConf.load(CONF_DIR / f"{config_name}.yaml").get("defaults", [])
    return any(
        isinstance(e, DictConfig) and any(k.split()[-1] == group for k in e) for e in defaults
    )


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


def check_overrides(prog: str, config_name: str, args: Sequence[str]) -> None:
    """Exit 2 with procrl's one-line message when an override names a key the config
    lacks or gives a value of the wrong type; from here on, warnings print one line each
    (:func:`one_line_warnings`). A ``plant=<file>.yaml`` in ``sys.argv`` is respelt for
    hydra (:func:`plant_file_arguments`)."""
    one_line_warnings(prog)
    given = list(args)
    try:
        args = plant_file_arguments(given, structure=_reads(config_name, STRUCTURES))
    except PlantFileError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        sys.exit(2)
    if args != given and sys.argv[1:] == given:  # hydra.main reads sys.argv
        sys.argv[1:] = args
    message = override_problem(config_name, args)
    if message is not None:
        print(f"{prog}: {message}", file=sys.stderr)
        sys.exit(2)
