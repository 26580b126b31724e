"""Training recipes judged on the paper plant's drift grid against the nominal-tuned PI.

What it measures
    For each recipe (a set of ``python -m procrl.train`` overrides, ``RECIPES`` below)
    and seed: one training, then the shipped controller on

    * the 27 drift cells of ``protocol=robustness`` (gain ×0.75…1.25, time constant
      ×0.7…1.3, dead time ±1, every combination; the public test's set-points), beside
      the PI tuned on the nominal plant, which keeps its gains in every cell;
    * the output step (+0.5) and the input step (+1.4) of that protocol;
    * the public test with measurement noise of std 0.05 on ``y``;
    * the nominal plant (the public test), against the optimum that knows it.

    Per recipe and seed it prints: the cells of 27 where procrl's return is above the
    PI's, the worst cell (procrl against the PI there, % of the PI's return; + is
    worse), the grid's mean return (the PI's beside it), the worst steady-state error
    over the cells (the mean ``|sp - y|`` over an episode's last 30 samples), the
    nominal return and its gap to the optimum, both steps and the noise against the
    PI, and the training's wall time. ``--markdown FILE`` writes the table, and every
    figure as JSON beside it.

How to run
    ``python benchmarks/robust_grid.py --recipes default robust --seeds 0 1 2``
    trains what ``--out`` (``outputs/results/robust``) lacks, two trainings at a time
    (4–8 min each on a 2-core CPU; ``--parallel 1`` for the training times alone),
    then judges each run (about a minute each). A recipe's runs are in
    ``<out>/<recipe>/<seed>``. ``--cells RECIPE …`` adds a table of every cell of those
    recipes, seed by seed.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

from procrl.baselines.pi import run_pi
from procrl.baselines.reference import OPTIMUM, PI, RL
from procrl.config import load_run_config
from procrl.files import CONFIG_FILE, METRICS_FILE
from procrl.plant.build import make_plant
from procrl.plant.protocol import TEST, TUNING_SETPOINTS
from procrl.reports.comparison import compare
from procrl.reports.robustness import RobustnessGrid, run_grid
from procrl.rl.controller import Controller

FAMILY = [
    "plant.randomize.gain=[0.75,1.25]",
    "plant.randomize.time_constant=[0.7,1.3]",
    "plant.randomize.delay=[-1,1]",
]
STEPS = ["env.random_output_step=0.5", "env.random_input_step=1.4"]
FULL = "structure=internal_model_full"  # the structure's keys beyond the default's
RECIPES = {  # overrides on python -m procrl.train
    "default": [],
    "robust": ["experiment=robust"],
    "family": [*FAMILY, *STEPS],
    "family_window": [*FAMILY, *STEPS, "state.d_y=6", "state.d_a=6"],
    "family_trim": [*FAMILY, *STEPS, "structure.trim_band=0.1"],
    "family_rest": [*FAMILY, *STEPS, FULL, "structure.trim_rest_gain=0.05"],
    "family_filter": [*FAMILY, *STEPS, "structure.mismatch_filter=2"],
    "rest": [FULL, "structure.trim_rest_gain=0.05"],
    "family_validate": [*FAMILY, *STEPS, "train.validate_on=family"],
    "asymmetric": [*FAMILY, *STEPS, "network.critic_sees_plant=true"],
    "mismatch": [*FAMILY, *STEPS, FULL, "structure.mismatch_channel=true"],
    "combined": [
        *FAMILY,
        *STEPS,
        "network.critic_sees_plant=true",
        FULL,
        "structure.mismatch_channel=true",
        "structure.trim_rest_gain=0.05",
        "train.validate_on=family",
    ],
    "robust_validate": ["experiment=robust", "train.validate_on=family"],
    "robust_long": ["experiment=robust", "train.total_frames=60000"],
    "robust_window": ["experiment=robust", "state.d_y=6", "state.d_a=6"],
    "asymmetric_mismatch": [
        *FAMILY,
        *STEPS,
        "network.critic_sees_plant=true",
        FULL,
        "structure.mismatch_channel=true",
    ],
}
NOISE = replace(TEST, name="noise", noise_std=0.05)
STEP_NAMES = ("output step +0.5", "input step +1.4")


def train(run_dir: Path, overrides: list[str]) -> float | None:
    """Train into ``run_dir`` unless it holds a finished run; the wall seconds taken
    (None: trained before, its time in ``time.txt``)."""
    timing = run_dir.parent / f"{run_dir.name}.time"
    if (run_dir / METRICS_FILE).is_file():
        return float(timing.read_text()) if timing.is_file() else None
    words = [
        sys.executable,
        "-m",
        "procrl.train",
        *overrides,
        f"hydra.run.dir={run_dir}",
        "train.progress=false",
        "train.baselines=false",
    ]
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with (run_dir.parent / f"{run_dir.name}.log").open("w") as handle:
        subprocess.run(words, stdout=handle, stderr=subprocess.STDOUT, check=True)
    wall = time.perf_counter() - start
    timing.write_text(f"{wall:.1f}\n")
    return wall


JUDGED = "robust_grid.json"  # a run's figures, kept in its folder: judged once


def judge(run_dir: Path, references: dict) -> dict:
    """The run's controller on the grid, the steps, the noise and the nominal plant;
    the PI's and the optimum's figures are computed once and kept in ``references``.
    A run judged before is read from its ``robust_grid.json``."""
    if (run_dir / JUDGED).is_file():
        return json.loads((run_dir / JUDGED).read_text())
    result = _judge(run_dir, references)
    (run_dir / JUDGED).write_text(json.dumps(result, indent=2))
    return result


def _judge(run_dir: Path, references: dict) -> dict:
    plant = make_plant(load_run_config(run_dir / CONFIG_FILE).plant)
    controller = Controller.load(run_dir)
    if "pi" not in references:  # every recipe's nominal plant is the paper's: one tuning
        references["pi"] = run_pi(run_dir, plant, TUNING_SETPOINTS)
    pi = references["pi"]
    grid = run_grid(controller, plant, RobustnessGrid(), pi=pi, optimum_horizon=None)
    cells = {}
    for row in grid["cells"]:
        figures = row["controllers"]
        cells[row["cell"]] = {
            "procrl": figures[RL]["return"],
            "pi": figures[PI]["return"],
            "ss_err": figures[RL]["ss_err"],
        }
    if "nominal" not in references:
        report, _ = compare(controller, plant, TEST, pi=pi)
        references["nominal"] = report["controllers"][OPTIMUM]["mean"]["return"]
    nominal, _ = compare(controller, plant, TEST, optimum_horizon=None)
    noise, _ = compare(controller, plant, NOISE, pi=pi, optimum_horizon=None)
    return {
        "cells": cells,
        "nominal": nominal["controllers"][RL]["mean"]["return"],
        "optimum": references["nominal"],
        "noise": {k: noise["controllers"][k]["mean"]["return"] for k in (RL, PI)},
    }


def summary(result: dict) -> dict:
    """The figures of one run that the table prints."""
    drift = {k: v for k, v in result["cells"].items() if k not in STEP_NAMES}
    gaps = {k: 100 * (v["pi"] - v["procrl"]) / abs(v["pi"]) for k, v in drift.items()}
    worst = max(gaps, key=gaps.get)
    steps = [result["cells"][name] for name in STEP_NAMES]
    noise = result["noise"]
    return {
        "ahead": sum(g < 0 for g in gaps.values()),
        "cells": len(gaps),
        "worst_gap": gaps[worst],
        "worst_cell": worst,
        "mean": statistics.fmean(v["procrl"] for v in drift.values()),
        "pi_mean": statistics.fmean(v["pi"] for v in drift.values()),
        "ss_err": max(v["ss_err"] for v in result["cells"].values()),
        "nominal": result["nominal"],
        "to_optimum": 100 * (result["optimum"] - result["nominal"]) / abs(result["optimum"]),
        "steps_ahead": sum(s["procrl"] > s["pi"] for s in steps),
        "noise_gap": 100 * (noise[PI] - noise[RL]) / abs(noise[PI]),
    }


def table(results: dict) -> str:
    lines = [
        "| recipe | seed | cells ahead of the PI | worst cell vs PI | grid mean (PI) | "
        "ss err max | nominal (vs optimum) | steps ahead | noise vs PI | training [s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (recipe, seed), (result, wall) in results.items():
        s = summary(result)
        lines.append(
            f"| {recipe} | {seed} | {s['ahead']} of {s['cells']} | {s['worst_gap']:+.1f} % "
            f"({s['worst_cell'].replace('time constant', 'τ')}) | {s['mean']:.2f} "
            f"({s['pi_mean']:.2f}) | {s['ss_err']:.3f} | {s['nominal']:.2f} "
            f"({s['to_optimum']:+.1f} %) | {s['steps_ahead']} of 2 | {s['noise_gap']:+.1f} % | "
            f"{'' if wall is None else f'{wall:.0f}'} |"
        )
    return "\n".join(lines)


def cell_table(results: dict, recipe: str) -> str:
    """Every cell for ``recipe``: the PI's return, and each seed's return and its gap to
    the PI [% of the PI's return; + is worse]."""
    runs = {seed: result for (r, seed), (result, _) in results.items() if r == recipe}
    seeds = sorted(runs)
    header = " | ".join(f"seed {s} | vs PI" for s in seeds)
    lines = [
        f"| {recipe}: cell | PI | {header} |",
        "|---|---|" + "---|---|" * len(seeds),
    ]
    for cell in runs[seeds[0]]["cells"]:
        pi = runs[seeds[0]]["cells"][cell]["pi"]
        parts = []
        for seed in seeds:
            value = runs[seed]["cells"][cell]["procrl"]
            parts.append(f"{value:.2f} | {100 * (pi - value) / abs(pi):+.1f} %")
        lines.append(f"| {cell.replace('time constant', 'τ')} | {pi:.2f} | {' | '.join(parts)} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/results/robust"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--recipes", nargs="+", default=["default", "robust"], choices=RECIPES)
    parser.add_argument("--parallel", type=int, default=2, help="trainings at a time")
    parser.add_argument("--train-only", action="store_true")
    parser.add_argument("--markdown", type=Path)
    parser.add_argument("--cells", nargs="*", default=[], help="recipes to list cell by cell")
    args = parser.parse_args()
    out = args.out.resolve()
    jobs = {
        (recipe, seed): (out / recipe / str(seed), [*RECIPES[recipe], f"seed={seed}"])
        for recipe in args.recipes
        for seed in args.seeds
    }
    with ThreadPoolExecutor(args.parallel) as pool:
        walls = dict(zip(jobs, pool.map(lambda job: train(*job), jobs.values()), strict=True))
    if args.train_only:
        return
    references: dict = {}
    results = {key: (judge(jobs[key][0], references), walls[key]) for key in jobs}
    text = "\n\n".join([table(results), *(cell_table(results, r) for r in args.cells)])
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
        raw = {f"{r}/{s}": {"wall_s": w, **res} for (r, s), (res, w) in results.items()}
        args.markdown.with_suffix(".json").write_text(json.dumps(raw, indent=2))


if __name__ == "__main__":
    main()
