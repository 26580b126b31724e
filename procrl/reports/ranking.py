"""One table over controllers of any kind: ``python -m procrl.report --rank <folder> …``.

Every evaluation folder below the folders given (``procrl.evaluate``'s, of a run or of a
controller from outside procrl: a ``.hydra/`` record beside ``metrics.json`` or
``robustness.json``) is read; the controllers it judged are ranked on the public test
(mean return, IAE, gap to the tuned PI) and on the drift grid (cells ahead of the tuned
PI, the worst cell's return, the mean over cells), each with where it came from. A
baseline (the tuned PI, SIMC, the optimum) appears once, from the first evaluation that
ran it: rank evaluations of one plant together.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from procrl.baselines.reference import PI, RL
from procrl.files import HYDRA_DIR, REPORT_METRICS_FILE, ROBUSTNESS_STEM

RANKING_FILE = "ranking.md"


@dataclass
class Entry:
    """One controller's figures, gathered from its evaluations."""

    name: str
    kind: str  # "run", "class", "onnx", "pi" or "baseline"
    source: str  # the run directory or the controller's spec
    test: dict | None = None  # mean figures on the public test
    gap_to_pi: float = math.nan
    cells: list[dict] = field(default_factory=list)  # per grid cell: return, PI's return
    folders: list[str] = field(default_factory=list)

    @property
    def ahead(self) -> str:
        with_pi = [c for c in self.cells if c["pi"] is not None]
        if not with_pi:
            return ""
        return f"{sum(c['return'] > c['pi'] for c in with_pi)} of {len(with_pi)}"

    @property
    def worst(self) -> float:
        return min((c["return"] for c in self.cells), default=math.nan)

    @property
    def mean(self) -> float:
        returns = [c["return"] for c in self.cells]
        return sum(returns) / len(returns) if returns else math.nan


def evaluation_folders(roots: list[Path]) -> list[Path]:
    """Every evaluation folder under ``roots`` (or a root that is one), in path order."""
    found = set()
    for root in roots:
        for record in [root / HYDRA_DIR, *root.rglob(HYDRA_DIR)]:
            folder = record.parent
            if (folder / f"{ROBUSTNESS_STEM}.json").is_file() or _is_comparison(folder):
                found.add(folder)
    return sorted(found)


def _is_comparison(folder: Path) -> bool:
    path = folder / REPORT_METRICS_FILE
    if not path.is_file():
        return False
    try:
        return "controllers" in json.loads(path.read_text())
    except ValueError:
        return False


def _identity(report: dict) -> tuple[str, str, str]:
    """The judged controller's label, its kind and its source (run or spec)."""
    outside = report.get("controller")
    label = report.get("judged", RL)
    if isinstance(outside, dict):
        return label, outside["kind"], outside["spec"]
    run = str(report.get("run", "?"))
    return f"{label} ({Path(run).name})", "run", run


def rank(roots: list[Path]) -> list[Entry]:
    """The controllers of every evaluation under ``roots``, best public-test return first
    (then the grid's mean)."""
    entries: dict[tuple[str, str], Entry] = {}
    for folder in evaluation_folders(roots):
        grid_file = folder / f"{ROBUSTNESS_STEM}.json"
        path = grid_file if grid_file.is_file() else folder / REPORT_METRICS_FILE
        report = json.loads(path.read_text())
        name, kind, source = _identity(report)
        judged = report.get("judged", RL)
        labels = report["cells"][0]["controllers"] if grid_file.is_file() else report["controllers"]
        for label in labels:
            key = (name, source) if label == judged else (label, "baseline")
            entry = entries.setdefault(
                key,
                Entry(name if label == judged else label, kind if label == judged else "baseline",
                      source if label == judged else f"beside {name}, {folder}"),
            )  # fmt: skip
            entry.folders.append(str(folder))
            if grid_file.is_file():
                if not entry.cells:
                    entry.cells = [
                        {
                            "return": c["controllers"][label]["return"],
                            "pi": c["controllers"].get(PI, {}).get("return"),
                        }
                        for c in report["cells"]
                    ]
            elif entry.test is None:
                entry.test = report["controllers"][label]["mean"]
                entry.gap_to_pi = report.get("gap_to_pi_pct", {}).get(label, math.nan)
    ordered = sorted(
        entries.values(),
        key=lambda e: (-(e.test or {}).get("return", -math.inf), -e.mean if e.cells else 0),
    )
    return ordered


def markdown(entries: list[Entry], roots: list[Path]) -> str:
    """The ranking as a markdown table, with its provenance line."""
    import procrl

    when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        f"Generated by `python -m procrl.report --rank {' '.join(str(r) for r in roots)}` on "
        f"{when}; procrl {procrl.__version__}.",
        "",
        "| rank | controller | kind | test return | IAE | gap to PI [%] | grid: ahead of PI "
        "| grid: worst | grid: mean | from |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k, e in enumerate(entries, 1):
        test = e.test or {}
        cells = [
            str(k),
            e.name,
            e.kind,
            _number(test.get("return")),
            _number(test.get("iae")),
            "" if math.isnan(e.gap_to_pi) else f"{e.gap_to_pi:+.1f}",
            e.ahead,
            _number(e.worst),
            _number(e.mean),
            e.source,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _number(value: float | None) -> str:
    return "" if value is None or math.isnan(value) else f"{value:.2f}"


def write_ranking(roots: list[Path], out: Path) -> Path:
    """``ranking.md`` in ``out``; a ValueError naming the folders when none holds an
    evaluation."""
    entries = rank(roots)
    if not entries:
        raise ValueError(
            f"no evaluation folder under {', '.join(str(r) for r in roots)}: run python -m "
            "procrl.evaluate run=<run> or controller=<spec> first"
        )
    out.mkdir(parents=True, exist_ok=True)
    path = out / RANKING_FILE
    path.write_text(markdown(entries, roots) + "\n")
    return path
