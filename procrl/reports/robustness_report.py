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
import re
import shlex
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

import procrl
from procrl.baselines.pi import PIController, run_pi
from procrl.baselines.reference import OPTIMUM, PI, RL
from procrl.config import load_run_config
from procrl.files import (
    BEST_FILE,
    CONFIG_FILE,
    EVALUATION_DIR,
    ROBUSTNESS_STEM,
    source_commit,
)
from procrl.plant.build import make_plant
from procrl.plant.lti import PlantSpec
from procrl.plant.protocol import TEST, Protocol, tuning_setpoints
from procrl.plotting import ZOOM
from procrl.reports.comparison import compare
from procrl.reports.report import Run, find_runs, interval, machine, sweep_span, trained_by, utc
from procrl.reports.robustness import RobustnessGrid, cell_name, in_z
from procrl.rl.controller import Controller

PROG = "python -m procrl.robustness_report"
EVALUATE_COMMAND = "python -m procrl.evaluate run=<run dir> protocol=robustness"
TABLE_FILE, SUMMARY_FILE = f"{ROBUSTNESS_STEM}.md", f"{ROBUSTNESS_STEM}.json"
AXES_FILE = f"{ROBUSTNESS_STEM}_axes.md"  # the cells that change one factor, and the steps
FIGURE_FILE = f"{ROBUSTNESS_STEM}_tracking.png"
FIGURE_CELL = (1.25, 1.0, 0)  # gain factor, time-constant factor, dead time [samples] drawn
FIGURE_SETPOINT = 3.0  # [y unit]
SEED_INDEPENDENT_TOLERANCE = 1e-6  # the PI's and the optimum's returns across runs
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
    for path in (run_dir / EVALUATION_DIR).glob(f"{ROBUSTNESS_STEM}-*/{SUMMARY_FILE}"):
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


def _cells(groups: list[Group]) -> list[dict]:
    """Every cell of the runs' grids once: the drifted plants in grid order, then the steps."""
    seen: dict[str, dict] = {}
    for group in groups:
        for result in group.results:
            for row in result["cells"]:
                where = {k: row[k] for k in ("gain", "time_constant", "delay") if k in row}
                seen.setdefault(row["cell"], {"cell": row["cell"], **where})
    cells = list(seen.values())
    return [c for c in cells if "gain" in c] + [c for c in cells if "gain" not in c]


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def _seed_independent(values: list[float]) -> dict:
    if not values:
        return {"mean": None, "min": None, "max": None, "differs": False}
    mean = sum(values) / len(values)
    differs = max(values) - min(values) > SEED_INDEPENDENT_TOLERANCE
    return {"mean": mean, "min": min(values), "max": max(values), "differs": differs}


def summarize(groups: list[Group]) -> dict:
    """The table's figures: per cell and group, and per group over all cells."""
    cells = _cells(groups)
    for cell in cells:
        references: dict[str, list[float]] = {PI: [], OPTIMUM: []}
        cell["groups"] = {}
        for group in groups:
            rows = [
                (run, row)
                for run, result in zip(group.runs, group.results, strict=True)
                for row in result["cells"]
                if row["cell"] == cell["cell"]
            ]
            if not rows:
                continue
            for label, values in references.items():
                values += [
                    r["controllers"][label]["return"] for _, r in rows if label in r["controllers"]
                ]
            returns = [r["controllers"][RL]["return"] for _, r in rows]
            gaps = [r["gap_to_pi_pct"] for _, r in rows if r.get("gap_to_pi_pct") is not None]
            worst_run, worst = max(rows, key=lambda p: p[1]["controllers"][RL]["ss_err"])
            with_pi = [r for _, r in rows if PI in r["controllers"]]
            mean, half = interval(returns)
            gap, gap_half = interval(gaps)
            cell["groups"][group.key] = {
                "seeds": [run.seed for run, _ in rows],
                "return": _finite(mean),
                "return_ci95": _finite(half),
                "ss_err_max": worst["controllers"][RL]["ss_err"],
                "ss_err_max_seed": worst_run.seed,
                "gap_to_pi_pct": _finite(gap),
                "gap_to_pi_pct_ci95": _finite(gap_half),
                "beats_pi_every_seed": (
                    len(with_pi) == len(rows)
                    and all(
                        r["controllers"][RL]["return"] > r["controllers"][PI]["return"]
                        for r in with_pi
                    )
                )
                if with_pi
                else None,
            }
        cell["pi_return"] = _seed_independent(references[PI])
        cell["optimum_return"] = _seed_independent(references[OPTIMUM])
    summaries = []
    for group in groups:
        own = [(c, c["groups"][group.key]) for c in cells if group.key in c["groups"]]
        scored = [(c, g) for c, g in own if g["beats_pi_every_seed"] is not None]
        worst_cell, worst = max(own, key=lambda p: p[1]["ss_err_max"])
        summaries.append(
            {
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
                "grids_differ": len({json.dumps(r["grid"], sort_keys=True) for r in group.results})
                > 1,
            }
        )
    return {"groups": summaries, "cells": cells}


def _short(cell: dict) -> str:
    if "gain" not in cell:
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
    if "gain" not in cell:
        return True
    return [cell["gain"] != 1, cell["time_constant"] != 1, cell["delay"] != 0].count(True) <= 1


def markdown(summary: dict, *, axes: bool = False) -> str:
    """The provenance line, the table, a line per group, the footnotes and the runs left
    out; with ``axes`` only the rows of :func:`on_an_axis` (the group lines still count
    every cell)."""
    groups, cells = summary["groups"], summary["cells"]
    if axes:
        cells = [c for c in cells if on_an_axis(c)]
    several = len(groups) > 1
    header = ["cell (gain, τ, dead time)", "PI", "optimum"]
    for g in groups:
        suffix = f" {g['key']}" if several else ""
        header += [f"return{suffix}", f"ss max{suffix}", f"vs PI{suffix} [%]"]
    lines = [
        f"Generated by `{summary['command']}` on {summary['generated']}; "
        f"{summary['runs_span']}; evaluations from {summary['evaluations_span']}; trained by "
        f"{summary['trained_by']}; report by procrl {summary['procrl']['version']} at "
        f"{summary['procrl']['commit']}; machine: {summary['machine']}.\n",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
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
    lines.append(
        "\nreturn: procrl's mean ± 95 % confidence half-width over seeds (Student t; no "
        "interval for one seed); ss max: its largest steady-state error over seeds; vs PI: "
        "% worse return than the PI tuned on the nominal plant (negative: better); PI, "
        "optimum: their returns (the optimum knows each cell's plant), the same for every seed."
    )
    lines.append("")
    for g in groups:
        name = f"{g['key']} = {g['label']}" if several else g["label"]
        worst = g["worst_ss_err"]
        beats = (
            f"beats the PI in every seed in {g['beats_pi_every_seed']} of "
            f"{g['cells_with_pi']} cells"
            if g["cells_with_pi"]
            else "no PI to compare with (baselines.pi=false)"
        )
        lines.append(
            f"- {name}: {len(g['seeds'])} seed{'s' * (len(g['seeds']) != 1)} "
            f"({', '.join(map(str, g['seeds']))}); {beats}; "
            f"worst ss err {worst['value']:.3f} ({worst['cell']}, seed {worst['seed']})."
        )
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


def _training(run: Run) -> tuple[PlantSpec, tuple[float, ...]]:
    """The run's training plant and the set-points its PI is tuned on (its config.yaml)."""
    path = run.directory / CONFIG_FILE
    try:
        config = load_run_config(path)
        low_high = config.get("setpoint") or {}
        setpoints = tuning_setpoints(low_high.get("low"), low_high.get("high"))
        return make_plant(config.plant), setpoints
    except (OmegaConfBaseException, ValueError, TypeError, AttributeError) as error:
        raise ValueError(
            f"{path} holds no training plant ({type(error).__name__}: {error}): give the "
            "config.yaml that procrl.train wrote"
        ) from None


def _controller_file(run: Run, evaluation: Path) -> Path:
    """The controller file that the evaluation scored (``controller=`` of procrl.evaluate)."""
    config = evaluation.parent / CONFIG_FILE
    try:
        name = OmegaConf.load(config).get("controller") if config.is_file() else None
    except OmegaConfBaseException:
        name = None
    return run.directory / str(name or BEST_FILE)


def _output_step(grid: RobustnessGrid) -> Protocol:
    """The grid's output-step protocol (the default step when the grid ran none)."""
    if not grid.output_step:
        grid = replace(grid, output_step=RobustnessGrid().output_step)
    return next(p for p in grid.steps() if p.name.startswith("output step"))


def _evaluated_on_training_plant(result: dict, plant: PlantSpec) -> bool:
    """Whether the evaluation's nominal plant (its step rows, or the unchanged cell) is
    ``plant``; True when the result holds no such row."""
    nominal = [
        row["plant"]
        for row in result["cells"]
        if "gain" not in row or (row["gain"], row["time_constant"], row["delay"]) == (1, 1, 0)
    ]
    if not nominal:
        return True
    expected = in_z(plant)
    return all(
        len(got) == len(want) and np.allclose(got, want, rtol=0.0, atol=1e-9)
        for row in nominal
        for got, want in zip((row["num"], row["den"]), expected, strict=True)
    )


def _draw(
    axes,
    rollout,
    *,
    dt: float,
    start: int,
    colour: str = "0.4",
    style: str = "-",
    label: str = "",
    setpoint_only: bool = False,
) -> None:
    """Episode 0 of ``rollout`` from sample ``start`` on: y on ``axes[0]`` and u on
    ``axes[1]``, or only its set-point on ``axes[0]``."""
    y = [0.0, *rollout["next", "y_true"][0, :, 0].tolist()]  # at rest at t = 0
    time_axis = [dt * t for t in range(len(y))]
    if setpoint_only:
        target = rollout["setpoint"][0, :, 0].tolist()
        axes[0].step(
            time_axis[start:-1],
            target[start:],
            where="post",
            color=colour,
            lw=0.8,
            label="set-point",
        )
        return
    u = rollout["next", "u_last"][0, :, 0].tolist()
    axes[0].plot(time_axis[start:], y[start:], style, color=colour, label=label)
    axes[1].step(time_axis[start:-1], u[start:], style, where="post", color=colour)


def tracking_figure(groups: list[Group]) -> tuple[Figure | None, list[str]]:
    """y (with its set-point) and u of each group's lowest-seed controller and of the PI
    tuned on its nominal plant, on the plant with gain ×1.25 at set-point 3 (left) and
    under the grid's output step on the nominal plant (right).

    Returns the figure (None when no group could be simulated) and a line per group that
    was not drawn or was evaluated on another plant than its training plant.
    """
    grid = RobustnessGrid(**groups[0].results[0]["grid"])
    gain, time_constant, delay = FIGURE_CELL
    drifted = replace(
        TEST, name=cell_name(*FIGURE_CELL), setpoints=[FIGURE_SETPOINT], figure_episodes=[0]
    )
    step = _output_step(grid)
    starts = (0, max(0, grid.step_time - 20))  # the drift's transient; the step's response
    figure = Figure(figsize=(11, 6.5), layout="constrained")
    axes = figure.subplots(2, 2, sharex="col")
    notes, loaded = [], []
    for k, group in enumerate(groups):
        run, evaluation = group.runs[0], group.evaluations[0]
        try:
            controller = Controller.load(_controller_file(run, evaluation))
            plant, setpoints = _training(run)
        except (FileNotFoundError, ValueError) as error:
            notes.append(f"not drawn in {FIGURE_FILE}: {group.label}: {error}")
            continue
        if not _evaluated_on_training_plant(group.results[0], plant):
            notes.append(
                f"{group.label} (seed {run.seed}) was evaluated on another plant than its "
                f"training plant (plant overrides of procrl.evaluate); {FIGURE_FILE} drifts "
                "the training plant."
            )
        loaded.append((k, group, controller, plant, setpoints))
    tuned: dict[str, PIController | None] = {}  # one PI per distinct nominal plant
    for _, group, _, plant, setpoints in loaded:
        key = f"{plant!r} {setpoints}"
        if key not in tuned:
            try:
                tuned[key] = run_pi(group.runs[0].directory, plant, setpoints)
            except ValueError as error:
                notes.append(f"no PI in {FIGURE_FILE} for {group.label}: {error}")
                tuned[key] = None
    several, drawn_pi, dt = len(groups) > 1, set(), 1.0
    for number, (k, group, controller, plant, setpoints) in enumerate(loaded):
        key = f"{plant!r} {setpoints}"
        name = f"{group.key}: {group.label}" if several else group.label
        dt = plant.period
        cases = [plant.perturbed(gain=gain, time_constant=time_constant, delay=delay), plant]
        for column, (protocol, case) in enumerate(zip((drifted, step), cases, strict=True)):
            _, rollouts = compare(controller, case, protocol, pi=tuned[key], optimum_horizon=None)
            line = {"dt": dt, "start": starts[column]}
            label = f"procrl {name}, seed {group.runs[0].seed}"
            _draw(axes[:, column], rollouts[RL], **line, colour=f"C{k}", style="-", label=label)
            if number == 0:
                _draw(axes[:, column], rollouts[RL], **line, setpoint_only=True)
            if PI in rollouts and key not in drawn_pi:
                label = PI if len(tuned) == 1 else f"PI tuned on {group.key}'s nominal plant"
                colour = "k" if len(tuned) == 1 else f"C{k}"
                _draw(axes[:, column], rollouts[PI], **line, colour=colour, style="--", label=label)
        drawn_pi.add(key)
    if not loaded:
        return None, notes
    axes[0, 0].set(
        ylabel="output y", title=f"{cell_name(*FIGURE_CELL)}, set-point {FIGURE_SETPOINT:g}"
    )
    axes[0, 1].set(
        title=f"{step.name} at sample {grid.step_time}, set-point {grid.step_setpoint:g}, "
        "nominal plant"
    )
    axes[1, 0].set(ylabel="input u")
    for ax in axes[1]:
        ax.set(xlabel=f"time (sampling period dt = {dt:g})")
    axes[0, 0].set_xlim(0, dt * 2 * ZOOM)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=8)
    figure.suptitle(
        "robustness: each group's lowest-seed controller (solid) and the PI tuned on the "
        "nominal plant (dashed)"
    )
    return figure, notes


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
