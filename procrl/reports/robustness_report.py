"""Robustness table of trained runs: ``python -m procrl.robustness_report <root> ...``.

``python -m procrl.robustness_report <root> [<root> ...] [--out DIR] [--no-figure]``

Reads, for every run under the roots (found and grouped as :func:`procrl.reports.report.find_runs`
does; runs of different roots are different groups), the latest ``robustness.json`` that
``python -m procrl.evaluate run=<run dir> protocol=robustness`` wrote under
``<run>/evaluation/robustness-<time>/``, and writes in ``--out`` (default: the first root):

- ``robustness.md``: one row per cell of the grid (drifted plants, then the step
  disturbances), per group the mean and 95 % confidence interval over seeds of procrl's
  return, its worst steady-state error over seeds and its return against the PI tuned on
  the nominal plant; once per row the PI's and the optimum's returns (seed-independent);
  then per group the number of seeds, the cells where procrl beats the PI in every seed
  and its worst steady-state error;
- ``robustness_axes.md``: the same with only the cells that change one factor (and the
  steps);
- ``robustness.json``: the same figures;
- ``robustness_tracking.png``: the lowest-seed controller of each group and the PI on the
  plant with a 25 % higher static gain at set-point 3, and under the grid's output step.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path

import procrl
from procrl.baselines.reference import OPTIMUM, PI, RL
from procrl.files import ROBUSTNESS_STEM, source_commit
from procrl.reports.report import Run, interval, machine, sweep_span, trained_by, utc
from procrl.reports.robustness_figures import FIGURE_FILE, tracking_figure
from procrl.reports.robustness_runs import EVALUATE_COMMAND, Group, collect

PROG = "python -m procrl.robustness_report"
TABLE_FILE, SUMMARY_FILE = f"{ROBUSTNESS_STEM}.md", f"{ROBUSTNESS_STEM}.json"
AXES_FILE = f"{ROBUSTNESS_STEM}_axes.md"  # the cells that change one factor, and the steps
SEED_INDEPENDENT_TOLERANCE = 1e-6  # the PI's and the optimum's returns across runs


def _cells(groups: list[Group]) -> list[dict]:
    """Every cell of the runs' grids once: the drifted plants in grid order, then the steps."""
    seen: dict[str, dict] = {}
    for group in groups:
        for result in group.results:
            for row in result["cells"]:
                keys = ("gain", "time_constant", "delay", "subject", "drift")
                where = {k: row[k] for k in keys if k in row}
                seen.setdefault(row["cell"], {"cell": row["cell"], **where})
    cells = list(seen.values())
    drifted = [c for c in cells if "gain" in c or "subject" in c]  # then the steps
    return drifted + [c for c in cells if c not in drifted]


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def _seed_independent(values: list[float]) -> dict:
    if not values:
        return {"mean": None, "min": None, "max": None, "differs": False}
    mean = sum(values) / len(values)
    differs = max(values) - min(values) > SEED_INDEPENDENT_TOLERANCE
    return {"mean": mean, "min": min(values), "max": max(values), "differs": differs}


def _rows(group: Group, cell: str) -> list[tuple[Run, dict]]:
    """The group's rows of ``cell``, each with the run it is of (runs without it left out)."""
    return [
        (run, row)
        for run, result in zip(group.runs, group.results, strict=True)
        for row in result["cells"]
        if row["cell"] == cell
    ]


def _beats_pi_every_seed(rows: list[tuple[Run, dict]]) -> bool | None:
    """Whether procrl's return is above the PI's in every row; None when no row has a PI."""
    with_pi = [r for _, r in rows if PI in r["controllers"]]
    if not with_pi:
        return None
    return len(with_pi) == len(rows) and all(
        r["controllers"][RL]["return"] > r["controllers"][PI]["return"] for r in with_pi
    )


def _cell_figures(rows: list[tuple[Run, dict]]) -> dict:
    """One group's figures in one cell, over the seeds of ``rows``."""
    returns = [r["controllers"][RL]["return"] for _, r in rows]
    gaps = [r["gap_to_pi_pct"] for _, r in rows if r.get("gap_to_pi_pct") is not None]
    worst_run, worst = max(rows, key=lambda p: p[1]["controllers"][RL]["ss_err"])
    mean, half = interval(returns)
    gap, gap_half = interval(gaps)
    return {
        "seeds": [run.seed for run, _ in rows],
        "return": _finite(mean),
        "return_ci95": _finite(half),
        "ss_err_max": worst["controllers"][RL]["ss_err"],
        "ss_err_max_seed": worst_run.seed,
        "gap_to_pi_pct": _finite(gap),
        "gap_to_pi_pct_ci95": _finite(gap_half),
        "beats_pi_every_seed": _beats_pi_every_seed(rows),
    }


def _group_summary(group: Group, cells: list[dict]) -> dict:
    """One group's figures over every cell it ran, and where its runs come from."""
    own = [(c, c["groups"][group.key]) for c in cells if group.key in c["groups"]]
    scored = [(c, g) for c, g in own if g["beats_pi_every_seed"] is not None]
    worst_cell, worst = max(own, key=lambda p: p[1]["ss_err_max"])
    return {
        "key": group.key,
        "label": group.label,
        "root": str(group.root),
        "overrides": group.overrides,
        "seeds": [r.seed for r in group.runs],
        "runs": [str(r.directory) for r in group.runs],
        "evaluations": [str(p) for p in group.evaluations],
        "beats_pi_every_seed": sum(bool(g["beats_pi_every_seed"]) for _, g in scored),
        "cells_with_pi": len(scored),
        "worst_ss_err": {
            "value": worst["ss_err_max"],
            "cell": worst_cell["cell"],
            "seed": worst["ss_err_max_seed"],
        },
        "skipped": sorted({s for r in group.results for s in r.get("skipped", [])}),
        "grids_differ": len({json.dumps(r["grid"], sort_keys=True) for r in group.results}) > 1,
    }


def summarize(groups: list[Group]) -> dict:
    """The table's figures: per cell and group, and per group over all cells."""
    cells = _cells(groups)
    for cell in cells:
        references: dict[str, list[float]] = {PI: [], OPTIMUM: []}
        cell["groups"] = {}
        for group in groups:
            rows = _rows(group, cell["cell"])
            if not rows:
                continue
            for label, values in references.items():
                values += [
                    r["controllers"][label]["return"] for _, r in rows if label in r["controllers"]
                ]
            cell["groups"][group.key] = _cell_figures(rows)
        cell["pi_return"] = _seed_independent(references[PI])
        cell["optimum_return"] = _seed_independent(references[OPTIMUM])
    return {"groups": [_group_summary(group, cells) for group in groups], "cells": cells}


def _short(cell: dict) -> str:
    if "gain" not in cell or "subject" in cell:  # a step, or one channel's drift
        return cell["cell"]
    return f"×{cell['gain']:g}, ×{cell['time_constant']:g}, {cell['delay']:+d}"


def _pm(mean: float | None, half: float | None, digits: int, sign: str = "") -> str:
    if mean is None:
        return "–"
    text = f"{mean:{sign}.{digits}f}"
    return text if half is None else f"{text} ± {half:.{digits}f}"


def _reference(figures: dict) -> str:
    if figures["mean"] is None:
        return "–"
    return f"{figures['mean']:.2f}" + (" †" if figures["differs"] else "")


def on_an_axis(cell: dict) -> bool:
    """Whether a row is a step or a drift cell that changes at most one factor."""
    if "gain" not in cell or "subject" in cell:  # a step, or one drift at a time
        return True
    return [cell["gain"] != 1, cell["time_constant"] != 1, cell["delay"] != 0].count(True) <= 1


def _provenance(summary: dict) -> str:
    """The line that says what made the table, from which runs, when and where."""
    return (
        f"Generated by `{summary['command']}` on {summary['generated']}; "
        f"{summary['runs_span']}; evaluations from {summary['evaluations_span']}; trained by "
        f"{summary['trained_by']}; report by procrl {summary['procrl']['version']}; "
        f"machine: {summary['machine']}.\n"
    )


def _table(groups: list[dict], cells: list[dict]) -> list[str]:
    """The table's header, rule and one row per cell."""
    several = len(groups) > 1
    one_at_a_time = any("subject" in c for c in cells)  # several loops or an ODE
    header = ["cell" if one_at_a_time else "cell (gain, τ, dead time)", "PI", "optimum"]
    for g in groups:
        suffix = f" {g['key']}" if several else ""
        header += [f"return{suffix}", f"ss max{suffix}", f"vs PI{suffix} [%]"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for cell in cells:
        row = [_short(cell), _reference(cell["pi_return"]), _reference(cell["optimum_return"])]
        for g in groups:
            figures = cell["groups"].get(g["key"])
            if figures is None:
                row += ["–"] * 3
                continue
            row += [
                _pm(figures["return"], figures["return_ci95"], 2),
                f"{figures['ss_err_max']:.3f}",
                _pm(figures["gap_to_pi_pct"], figures["gap_to_pi_pct_ci95"], 1, "+"),
            ]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _group_line(g: dict, several: bool) -> str:
    """A group's seeds, the cells where it beats the PI in every seed, its worst error."""
    name = f"{g['key']} = {g['label']}" if several else g["label"]
    worst = g["worst_ss_err"]
    beats = (
        f"beats the PI in every seed in {g['beats_pi_every_seed']} of {g['cells_with_pi']} cells"
        if g["cells_with_pi"]
        else "no PI to compare with (baselines.pi=false)"
    )
    return (
        f"- {name}: {len(g['seeds'])} seed{'s' * (len(g['seeds']) != 1)} "
        f"({', '.join(map(str, g['seeds']))}); {beats}; "
        f"worst ss err {worst['value']:.3f} ({worst['cell']}, seed {worst['seed']})."
    )


def markdown(summary: dict, *, axes: bool = False) -> str:
    """The provenance line, the table, a line per group, the footnotes and the runs left
    out; with ``axes`` only the rows of :func:`on_an_axis` (the group lines still count
    every cell)."""
    groups, cells = summary["groups"], summary["cells"]
    if axes:
        cells = [c for c in cells if on_an_axis(c)]
    lines = [_provenance(summary), *_table(groups, cells)]
    lines.append(
        "\nreturn: procrl's mean ± 95 % confidence half-width over seeds (Student t; no "
        "interval for one seed); ss max: its largest steady-state error over seeds; vs PI: "
        "% worse return than the PI tuned on the nominal plant (negative: better); PI, "
        "optimum: their returns (the optimum knows each cell's plant), the same for every seed."
    )
    lines.append("")
    lines += [_group_line(g, len(groups) > 1) for g in groups]
    lines += [f"\n{note}" for note in summary["notes"]]
    if summary["no_evaluation"]:
        lines.append(f"\nNo robustness evaluation (`{EVALUATE_COMMAND}` makes one):")
        lines += [
            f"- {m['run']} (seed {m['seed']}, {m['group']}): no robustness evaluation"
            for m in summary["no_evaluation"]
        ]
    return "\n".join(lines) + "\n"


def _notes(summary: dict) -> list[str]:
    notes = []
    for name, key in (("PI", "pi_return"), ("optimum", "optimum_return")):
        differing = [c for c in summary["cells"] if c[key]["differs"]]
        if differing:
            spans = "; ".join(
                f"{_short(c)}: {c[key]['min']:.4f} to {c[key]['max']:.4f}" for c in differing
            )
            notes.append(
                f"† the {name} return differs across runs (other training or evaluation "
                f"plants?) in {spans}; shown is the mean over runs, robustness.json of each "
                "run holds its own."
            )
    for g in summary["groups"]:
        if g["grids_differ"]:
            notes.append(
                f"the runs of {g['label']} were evaluated on different grids: each cell's "
                "figures are over the seeds that ran it."
            )
        notes += [f"not run in {g['label']}: {s}" for s in g["skipped"]]
    return notes


def _json_safe(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def robustness_report(
    roots: list[Path], out: Path | None = None, *, command: str = PROG, figure: bool = True
) -> list[Path]:
    """Write the robustness table (markdown and JSON) and the tracking figure of the runs
    under ``roots`` in ``out`` (default: the first root); return the paths written."""
    if not roots:
        raise ValueError("no root given: give a run directory or a sweep of runs")
    groups, missing = collect(roots)
    evaluated = [run for group in groups for run in group.runs]
    written = [path.stat().st_mtime for group in groups for path in group.evaluations]
    summary = {
        "command": command,
        "generated": utc(time.time()),
        "procrl": {"version": procrl.__version__, "commit": source_commit()},
        "machine": machine(),
        "trained_by": trained_by(evaluated),
        "runs_span": sweep_span(evaluated),
        "evaluations_span": f"{utc(min(written))} to {utc(max(written))}",
        **summarize(groups),
        "no_evaluation": missing,
    }
    notes = _notes(summary)
    drawing = None
    if figure:
        drawing, more = tracking_figure(groups)
        notes += more
    summary["notes"] = notes
    out = out or roots[0]
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / TABLE_FILE, out / SUMMARY_FILE, out / AXES_FILE]
    paths[0].write_text(markdown(summary))
    paths[2].write_text(markdown(summary, axes=True))
    paths[1].write_text(json.dumps(_json_safe(summary), indent=2, ensure_ascii=False) + "\n")
    if drawing is not None:
        paths.append(out / FIGURE_FILE)
        drawing.savefig(paths[-1], dpi=110)
    return paths


def main(argv: list[str] | None = None) -> None:
    """``python -m procrl.robustness_report``: exit status 2 with a one-line message for
    roots that hold no evaluated run."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument(
        "roots", type=Path, nargs="+", help="run directories or sweeps of runs (one group each)"
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="where to write (default: the first root)"
    )
    parser.add_argument(
        "--no-figure",
        action="store_true",
        help=f"skip {FIGURE_FILE} (it loads each group's controller and tunes its PI)",
    )
    arguments = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(arguments)
    command = shlex.join([*PROG.split(), *arguments])
    try:
        paths = robustness_report(args.roots, args.out, command=command, figure=not args.no_figure)
    except ValueError as error:
        print(f"procrl.robustness_report: {error}", file=sys.stderr)
        sys.exit(2)
    print(paths[0].read_text())
    print(f"written: {', '.join(str(p) for p in paths)}")
