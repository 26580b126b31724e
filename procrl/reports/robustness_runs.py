"""The runs that ``python -m procrl.robustness_report`` reads: found and grouped as
:func:`procrl.reports.report.find_runs` does (runs of different roots are different
groups), each with the latest ``robustness.json`` that ``procrl.evaluate
protocol=robustness`` wrote under ``<run>/evaluation/robustness-<time>/``."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from procrl.baselines.reference import RL
from procrl.files import CONFIG_FILE, EVALUATION_DIR, ROBUSTNESS_STEM
from procrl.reports.report import Run, find_runs

EVALUATE_COMMAND = "python -m procrl.evaluate run=<run dir> protocol=robustness"
RESULT_FILE = f"{ROBUSTNESS_STEM}.json"  # what that command writes in its folder
_STAMP = re.compile(rf"^{ROBUSTNESS_STEM}-(\d{{8}}-\d{{6}})(?:-(\d+))?$")  # evaluate's folders


@dataclass
class Group:
    """The evaluated runs of one group: one root and one set of overrides.

    Parameters
    ----------
    key : str
        Short name of the group in the table's headers ("A", "B", …).
    label : str
        The root's name, with the overrides when the root holds several groups.
    root : Path
        The directory the runs were found under.
    overrides : str
        The overrides that set the group apart in its root (``procrl.report``'s group).
    runs : list of Run
        The runs with a robustness evaluation, lowest seed first.
    evaluations : list of Path
        Each run's latest ``robustness.json``, in the order of ``runs``.
    results : list of dict
        Their contents.
    """

    key: str
    label: str
    root: Path
    overrides: str
    runs: list[Run] = field(default_factory=list)
    evaluations: list[Path] = field(default_factory=list)
    results: list[dict] = field(default_factory=list)


def latest_evaluation(run_dir: Path) -> Path | None:
    """The ``robustness.json`` of the latest ``protocol=robustness`` evaluation of a run
    (by its folder's time stamp, then its counter); None when it has none."""
    found = []
    for path in (run_dir / EVALUATION_DIR).glob(f"{ROBUSTNESS_STEM}-*/{RESULT_FILE}"):
        match = _STAMP.match(path.parent.name)
        if match:
            found.append(((match.group(1), int(match.group(2) or 0)), path))
    return max(found)[1] if found else None


def _read(path: Path) -> dict:
    try:
        result = json.loads(path.read_text())
        if not all(RL in row["controllers"] for row in result["cells"]):
            raise KeyError(RL)
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(
            f"{path} is not a robustness.json of procrl.evaluate ({type(error).__name__}: "
            f"{error}): rerun {EVALUATE_COMMAND}"
        ) from None
    return result


def _root_names(roots: list[Path]) -> list[str]:
    names = [root.resolve().name or str(root) for root in roots]
    return [str(root) if names.count(n) > 1 else n for root, n in zip(roots, names, strict=True)]


def _key(index: int) -> str:
    return chr(ord("A") + index) if index < 26 else f"G{index + 1}"


def collect(roots: list[Path]) -> tuple[list[Group], list[dict]]:
    """The groups of evaluated runs under ``roots`` and the runs without a robustness
    evaluation (their directory, seed and group)."""
    resolved = [root.resolve() for root in roots]
    for root, path in zip(roots, resolved, strict=True):
        if not root.is_dir():
            raise ValueError(f"{root} is not a directory: give a run directory or a sweep of runs")
        if resolved.count(path) > 1:
            raise ValueError(f"{root} is given twice: give each root once")
    groups, missing = [], []
    for root, name in zip(roots, _root_names(roots), strict=True):
        runs = find_runs(root)
        if not runs:
            raise ValueError(f"no procrl runs under {root} (no {CONFIG_FILE} found)")
        overrides = sorted({r.group for r in runs})
        for override in overrides:
            label = name if len(overrides) == 1 else f"{name} {override}"
            group = Group(_key(len(groups)), label, root, override)
            members = sorted(
                (r for r in runs if r.group == override), key=lambda r: (r.seed, r.directory)
            )
            for run in members:
                path = latest_evaluation(run.directory)
                if path is None:
                    missing.append({"run": str(run.directory), "seed": run.seed, "group": label})
                    continue
                group.runs.append(run)
                group.evaluations.append(path)
                group.results.append(_read(path))
            if group.runs:
                groups.append(group)
    if not groups:
        raise ValueError(
            f"no run under {', '.join(str(r) for r in roots)} has a robustness evaluation: "
            f"make one per run with `{EVALUATE_COMMAND}`"
        )
    return groups, missing
