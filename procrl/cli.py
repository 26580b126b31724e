"""Command-line checks shared by procrl's hydra entry points: the runtime's check of the
overrides against the composed config (:mod:`procrl_runtime.overrides`: the closest key
that exists, the option that has the key, the key and the type its schema expects) on
procrl's configs, with what replaces a key procrl's config no longer has, and the
``plant=<file>`` a plant file is given as.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

import procrl.schemas  # noqa: F401  (stores the typed schemas the YAML options extend)
from procrl.config import RETIRED_KEYS
from procrl.files import CONF_DIR
from procrl_runtime import overrides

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


def _missing_plant(asked: str) -> str | None:
    """procrl's own line for ``plant=identified``: the file procrl.identify wrote."""
    if asked != f"plant={IDENTIFIED}":
        return None
    newest = sorted(Path("outputs/identify").glob(f"*/*/plant/{IDENTIFIED}.yaml"))
    example = str(newest[-1]) if newest else f"<identify's out>/plant/{IDENTIFIED}.yaml"
    return (
        f"plant={IDENTIFIED} is the file procrl.identify wrote: give its path, "
        f"plant={example} (procrl.identify prints the whole command)"
    )


def override_problem(config_name: str, args: Sequence[str]) -> str | None:
    """What is wrong with the first override in ``args`` (a key procrl's config does not
    have, an option a group lacks, a value of the wrong type), or None
    (:func:`procrl_runtime.overrides.override_problem` on procrl's configs)."""
    return overrides.override_problem(
        config_name,
        args,
        CONF_DIR,
        retired=RETIRED_KEYS,
        groups=("protocol",),
        missing_option=_missing_plant,
    )


def _reads(config_name: str, group: str) -> bool:
    """Whether the primary config's defaults list names ``group`` (plant_structure:
    procrl.train's, not procrl.plant_server's)."""
    defaults = OmegaConf.load(CONF_DIR / f"{config_name}.yaml").get("defaults", [])
    return any(
        isinstance(e, DictConfig) and any(k.split()[-1] == group for k in e) for e in defaults
    )


def check_overrides(prog: str, config_name: str, args: Sequence[str]) -> None:
    """Exit 2 with procrl's one-line message when an override names a key the config
    lacks or gives a value of the wrong type; from here on, warnings print one line each
    (:func:`one_line_warnings`). A ``plant=<file>.yaml`` in ``sys.argv`` is respelt for
    hydra (:func:`plant_file_arguments`)."""
    overrides.one_line_warnings(prog)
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


def training_config(plant: str, overrides: Sequence[str] = ()) -> DictConfig:
    """procrl's training config for ``plant`` (an option's name or a plant file's path),
    with the experiment of the same name where there is one (``experiment=woodberry``:
    the column's set-points, window and structure) before ``overrides``."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    own = (CONF_DIR / "experiment" / f"{plant}.yaml").is_file()
    args = [*([f"experiment={plant}"] if own else []), *overrides, f"plant={plant}"]
    args = plant_file_arguments(args, structure=True)
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose("config", overrides=args)
    finally:
        GlobalHydra.instance().clear()
