"""Tables of a sweep: ``python -m procrl.report <multirun dir> [--out DIR]``.

Reads every run under the directory (its ``config.yaml``, ``metrics.json`` and
``.hydra/overrides.yaml``), groups the runs by the overrides that differ except the
seed, and writes ``report.md``, ``report.csv`` and ``learning_curves.png``: the mean and
95 % confidence interval over seeds of the best controller's public-test return, IAE,
TV and gap to the optimum, and the learning curves (mean with a band). It reports what
has finished in a sweep still running, and lists the runs that have not (yet).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import torch
from matplotlib.figure import Figure
from omegaconf import OmegaConf
from scipy import stats
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import procrl
from procrl.baselines.reference import RL
from procrl.files import CONFIG_FILE, HYDRA_DIR, METRICS_FILE, TENSORBOARD_DIR
from procrl.plant.protocol import EVAL_ALPHA
from procrl.reports.ranking import write_ranking

INTERVALS = (  # ± 95 % CI
    "return",
    "iae",
    "tv",
    "ss_err",
    "gap_to_optimum_pct",
    "gap_to_pi_pct",
    "gap_to_simc_pct",
)
METRICS = (*INTERVALS, "wall_time_s")
STALE_AFTER_S = 600  # an unfinished run untouched this long is reported as failed


@dataclass
class Run:
    directory: Path
    group: str
    seed: int
    metrics: dict | None  # None: not finished
    curve: list[tuple[int, float]] = field(default_factory=list)


def _overrides(directory: Path) -> list[str]:
    path = directory / HYDRA_DIR / "overrides.yaml"
    return [str(o) for o in OmegaConf.load(path)] if path.is_file() else []


def _figures(metrics: dict) -> dict[str, float]:
    best = metrics["best"]["test"]
    comparison = metrics.get("comparison", {})
    return {
        "return": best["return"],
        "iae": best["iae"],
        "tv": best["tv"],
        "ss_err": best.get("ss_err", math.nan),
        "gap_to_optimum_pct": comparison.get("gap_to_optimum_pct", {}).get(RL, math.nan),
        "gap_to_pi_pct": comparison.get("gap_to_pi_pct", {}).get(RL, math.nan),
        "gap_to_simc_pct": comparison.get("gap_to_simc_pct", {}).get(RL, math.nan),
        "wall_time_s": metrics.get("wall_time_s", math.nan),
    }


def _curve(directory: Path) -> list[tuple[int, float]]:
    events_dir = directory / TENSORBOARD_DIR
    if not events_dir.is_dir():
        return []
    accumulator = EventAccumulator(str(events_dir)).Reload()
    if "eval/test_return" not in accumulator.Tags()["scalars"]:
        return []
    return [(e.step, e.value) for e in accumulator.Scalars("eval/test_return")]


def find_runs(root: Path) -> list[Run]:
    """Every procrl run below ``root`` (a directory holding its config.yaml), grouped by
    the overrides that differ between runs, the seed aside."""
    found = []
    for config in sorted(root.rglob(CONFIG_FILE)):
        directory = config.parent
        if directory.name == HYDRA_DIR or "evaluation" in directory.relative_to(root).parts:
            continue
        seed = int(OmegaConf.load(config).get("seed", 0))
        # hydra.* (where a run writes, its launcher) and the progress bar change no figure
        kept = {
            o
            for o in _overrides(directory)
            if not o.startswith(("seed=", "hydra.", "hydra/", "train.progress="))
        }
        metrics_file = directory / METRICS_FILE
        metrics = json.loads(metrics_file.read_text()) if metrics_file.is_file() else None
        found.append((directory, kept, seed, metrics))
    common = set.intersection(*(kept for _, kept, _, _ in found)) if found else set()
    return [
        Run(directory, " ".join(sorted(kept - common)) or "(all alike)", seed, metrics)
        for directory, kept, seed, metrics in found
    ]


def interval(values: list[float]) -> tuple[float, float]:
    """Mean and the half-width of its 95 % confidence interval (Student t; nan for n < 2)."""
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return math.nan, math.nan
    mean = statistics.fmean(finite)
    if len(finite) < 2:
        return mean, math.nan
    half = stats.t.ppf(0.975, len(finite) - 1) * statistics.stdev(finite) / math.sqrt(len(finite))
    return mean, half


def summarize_groups(runs: list[Run]) -> list[dict]:
    rows = []
    for group in sorted({r.group for r in runs}):
        done = [r for r in runs if r.group == group and r.metrics is not None]
        row: dict = {"group": group, "seeds": len(done)}
        row["no_baselines"] = any("comparison" not in r.metrics for r in done)
        for name in METRICS:
            mean, half = interval([_figures(r.metrics)[name] for r in done])
            row[name], row[f"{name}_ci95"] = mean, half
        rows.append(row)
    return rows


def unfinished(runs: list[Run], now: float) -> list[str]:
    lines = []
    for r in runs:
        if r.metrics is None:
            age = now - max(p.stat().st_mtime for p in r.directory.rglob("*") if p.is_file())
            state = "failed (no output for 10 min)" if age > STALE_AFTER_S else "running"
            lines.append(f"- {r.directory} (seed {r.seed}, {r.group}): {state}")
    return lines


def machine() -> str:
    """What the report (and, run here, the sweep) ran on: CPU model, cores, OS, torch."""
    model = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        names = [
            ln.split(":", 1)[1].strip()
            for ln in cpuinfo.read_text().splitlines()
            if ln.startswith("model name")
        ]
        model = names[0] if names else model
    return (
        f"{model}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}, torch {torch.__version__}"
    )


def utc(seconds: float) -> str:
    return datetime.fromtimestamp(seconds, UTC).strftime("%Y-%m-%d %H:%M UTC")


def sweep_span(runs: list[Run]) -> str:
    """When the sweep ran: first run started (its config written) to last run finished."""
    started = [(r.directory / CONFIG_FILE).stat().st_mtime for r in runs]
    finished = [(r.directory / METRICS_FILE).stat().st_mtime for r in runs if r.metrics]
    end = utc(max(finished)) if finished else "(none finished)"
    return f"runs from {utc(min(started))} to {end}"


def trained_by(runs: list[Run]) -> str:
    """The procrl versions that trained the finished runs (their commits stay in each
    run's ``metrics.json``: one provenance line names versions, not hashes)."""
    found = sorted(
        {
            f"procrl {r.metrics['procrl']['version']}"
            for r in runs
            if r.metrics and "procrl" in r.metrics
        }
    )
    return ", ".join(found) or "a procrl that did not record its version"


def markdown(
    rows: list[dict],
    missing: list[str],
    root: Path | None = None,
    span: str = "",
    runs: list[Run] = (),
) -> str:
    lines = [
        f"Generated by `python -m procrl.report {root or '<dir>'}` on {utc(time.time())}"
        f"{'; ' + span if span else ''}; trained by {trained_by(runs)}; report by procrl "
        f"{procrl.__version__}; machine: {machine()}.\n",
        "| overrides | seeds | test return | IAE | TV | ss err | gap to optimum [%] "
        "| gap to PI [%] | gap to SIMC [%] | wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        digits = {m: 3 if m == "ss_err" else 2 for m in INTERVALS}  # offsets are small
        cells = [f"{row[m]:.{digits[m]}f} ± {row[m + '_ci95']:.{digits[m]}f}" for m in INTERVALS]
        cells.append(f"{row['wall_time_s']:.0f}")
        lines.append(f"| {row['group']} | {row['seeds']} | " + " | ".join(cells) + " |")
    alpha = ", ".join(f"{a:g}" for a in EVAL_ALPHA)
    lines.append(
        "\nmean ± 95 % confidence half-width over seeds (Student t) of the controller "
        f"kept by validation, on the public test (alpha = ({alpha})); gaps: % worse than "
        "the optimum's, the tuned PI's and the SIMC PI's return (negative: better; nan "
        "where a run's comparison has no such reference, e.g. SIMC for several loops); "
        "wall: mean run time as run, beside the sweep's other jobs."
    )
    without = sorted({row["group"] for row in rows if row.get("no_baselines")})
    if without:
        lines.append(
            "\ngaps not computed (nan) for runs trained with train.baselines=false "
            f"(debug=smoke sets it): {', '.join(without)}. `python -m procrl.evaluate "
            "run=<run dir>` computes it for one run."
        )
    if missing:
        lines += ["\nNot finished:", *missing]
    return "\n".join(lines) + "\n"


def curves_figure(runs: list[Run]) -> Figure:
    figure = Figure(figsize=(8, 4.5), layout="constrained")
    ax = figure.subplots()
    for k, group in enumerate(sorted({r.group for r in runs})):
        curves = [r.curve for r in runs if r.group == group and r.curve]
        if not curves:
            continue
        steps = sorted(set.intersection(*(set(s for s, _ in c) for c in curves)))
        values = [[dict(c)[s] for c in curves] for s in steps]
        mean = [statistics.fmean(v) for v in values]
        spread = [statistics.stdev(v) if len(v) > 1 else 0.0 for v in values]
        ax.plot(steps, mean, color=f"C{k}", label=f"{group} (n={len(curves)})")
        ax.fill_between(
            steps,
            [m - s for m, s in zip(mean, spread, strict=True)],
            [m + s for m, s in zip(mean, spread, strict=True)],
            color=f"C{k}",
            alpha=0.2,
        )
    # the baselines' returns on the same protocol, from the runs' own comparisons
    references: dict[str, list[float]] = {}
    for r in runs:
        for name, figures in ((r.metrics or {}).get("comparison", {}).get("mean", {})).items():
            if name != "procrl":
                references.setdefault(name, []).append(figures["return"])
    for k, (name, values) in enumerate(sorted(references.items())):
        ax.axhline(statistics.fmean(values), color="k", ls=("--", ":")[k % 2], lw=1, label=name)
    ax.set(
        xlabel="collected frames",
        ylabel="public-test return (greedy)",
        title="learning curves: mean ± 1 std over seeds",
    )
    shown = [v for r in runs for _, v in r.curve] + [max(v) for v in references.values()]
    if shown:  # zoom on the band near the best return (far worse arms are in the table)
        highest = max(shown)
        ax.set_ylim(
            bottom=max(ax.get_ylim()[0], highest - 1.5 * abs(highest) - 1),
            top=highest + 0.1 * abs(highest) + 0.5,
        )
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    return figure


def report(root: Path, out: Path | None = None) -> Path:
    """Write the sweep's tables and learning curves; return the markdown file."""
    if not root.is_dir():
        raise ValueError(f"{root} is not a directory: give a hydra multirun dir")
    runs = find_runs(root)
    if not runs:
        raise ValueError(f"no procrl runs under {root} (no {CONFIG_FILE} found)")
    for r in runs:
        r.curve = _curve(r.directory)
    out = out or root
    out.mkdir(parents=True, exist_ok=True)
    rows = summarize_groups(runs)
    path = out / "report.md"
    path.write_text(markdown(rows, unfinished(runs, time.time()), root, sweep_span(runs), runs))
    with (out / "report.csv").open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    curves_figure(runs).savefig(out / "learning_curves.png", dpi=110)
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m procrl.report", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "root", type=Path, nargs="+", help="a multirun directory (or any folder of runs)"
    )
    parser.add_argument("--out", type=Path, default=None, help="where to write (default: root)")
    parser.add_argument(
        "--rank",
        action="store_true",
        help="rank the controllers of every evaluation folder under the roots (runs and "
        "controllers from outside procrl): ranking.md",
    )
    args = parser.parse_args(argv)
    if args.rank:
        try:
            path = write_ranking(args.root, args.out or args.root[0])
        except ValueError as error:
            print(f"procrl.report: {error}", file=sys.stderr)
            sys.exit(2)
        print(path.read_text())
        print(f"written: {path}")
        return
    if len(args.root) != 1:
        parser.error("one multirun directory (several folders: --rank)")
    args.root = args.root[0]
    try:
        path = report(args.root, args.out)
    except ValueError as error:
        print(f"procrl.report: {error}", file=sys.stderr)
        sys.exit(2)
    print(path.read_text())
    print(f"written: {path}, {path.with_suffix('.csv')}, {path.parent / 'learning_curves.png'}")
