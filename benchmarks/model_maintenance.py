"""Keeping the model true: a deployed controller on a drifted plant, its drift flagged,
the plant re-identified from the loop's own log, the controller fine-tuned from itself.

What it measures
    The deployed controller is the default trained on the paper plant (``--run``: one
    run per seed of it), exported. For each drifted plant (the drift grid's
    8 corners: gain × 0.75 / 1.25, time constant × 0.7 / 1.3, dead time ± 1 sample; and
    gain × 0.8 and × 1.25 alone):

    1. the loop runs as ``procrl.serve`` runs it (``procrl.deploy.simulation``: the
       supervisor, the drift monitor, ``samples.csv``), ``--samples`` samples with
       measurement noise of 1 % of the set-points' span and an operator's integer
       set-points in 0 … 5 held 100–250 samples each; printed: the sample of the
       monitor's first flag and how many samples after the second set-point change
       (the first the monitor can judge) it came;
    2. ``python -m procrl.identify data=<that samples.csv>`` (the deployed run found from
       the log's folder): the static gain's error against the drifted plant's and the
       dead time against its whole samples;
    3. the command identify prints (``init=<deployed run> experiment=fine_tune``), its
       frames and seconds (the process's wall clock, start-up and final comparison
       included; alone on the machine only where nothing else runs);
    4. on the drifted plant, without noise: the fine-tuned controller beside the
       deployed one (its own, stale, model), the PI with the deployed run's gains, the PI
       the fine-tune tuned on the re-identified model and the SIMC PI of it, on
       ``constant`` set-points (with the optimum that knows the plant), ``changes``, an
       ``output_step`` and a ``load_step`` (``benchmarks/processes.py``'s conditions);
       the offset at rest (``processes.py``'s ``rest_conditions``).

    Then the nominal plant, ``--nominal-samples`` with noise, set-point changes, an
    output step of 1 and a load step of 1.4 (10 % of the input the set-points need):
    the monitor's flags there (false alarms).

How to run
    ``python benchmarks/model_maintenance.py --out outputs/results/maintenance --run
    <default run>`` (every cell: 3–4 min each on a 2-core CPU; ``--run`` several, one
    per seed of the default); ``--cells corners`` for the 8 corners only, ``--cells
    0.75,1.3,1 0.8,1,0`` for some; ``--markdown FILE`` writes the tables there too;
    ``--overrides init_gain=false --arm no_gain`` fine-tunes without the carried gain,
    beside the printed command's runs. A cell's folder left from an earlier call is
    re-judged, not re-trained (delete it to start again).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parent))
from processes import conditions, rest_conditions

from procrl.baselines.pi import PIController, recorded_gains
from procrl.baselines.reference import OPTIMUM, PI, RL
from procrl.baselines.simc import SIMC, simc_pi
from procrl.config import load_run_config
from procrl.deploy.export import export
from procrl.deploy.simulation import Disturbances, operator_setpoints, simulate_serve
from procrl.files import CONFIG_FILE, METRICS_FILE
from procrl.plant.build import make_plant
from procrl.plant.spec import PlantSpec
from procrl.reports.comparison import DEPLOYED, DEPLOYED_PI, compare
from procrl.rl.controller import Controller
from procrl_runtime import ONNX_FILE, OnnxController

PAPER = PlantSpec(num=[0.05], den=[1.0, -0.86, 0.0, 0.0], dt=1.0, u_min=-10.0, u_max=30.0)
DEAD_TIME = 2  # the paper plant's, in samples (z^-3 with the hold's one)
NOISE = 0.05  # 1 % of the set-points' span 0 … 5
CORNERS = [(g, t, d) for g in (0.75, 1.25) for t in (0.7, 1.3) for d in (-1, 1)]
CELLS = [*CORNERS, (0.8, 1.0, 0), (1.25, 1.0, 0)]
CONDITIONS = ("constant", "changes", "output_step", "load_step")
REFERENCES = (DEPLOYED, DEPLOYED_PI, PI, SIMC)


@dataclass(frozen=True)
class Truth:
    """The drifted plant as ``processes.conditions`` reads a process."""

    plant: PlantSpec
    gain: float
    time_constant: float
    dead_time: float


def drifted(gain: float, time_constant: float, delay: int) -> Truth:
    plant = PAPER.perturbed(gain=gain, time_constant=time_constant, delay=delay)
    pole = 0.86 ** (1.0 / time_constant)
    return Truth(plant, plant.steady_state_gain, -1.0 / math.log(pole), DEAD_TIME + delay)


def name_of(cell: tuple[float, float, int]) -> str:
    g, t, d = cell
    return f"gain{g:g}_tau{t:g}_dead{d:+d}"


def run_loop(
    onnx: Path, run: Path, truth: Truth, folder: Path, samples: int, seed: int, **steps
) -> tuple[Path, int | None, int]:
    """The loop's log on ``truth``, its first flag and the sample of the second set-point
    change."""
    controller = OnnxController.load(onnx)
    rng = np.random.default_rng(seed)
    sp = operator_setpoints(samples, 0, 5, rng)
    log = simulate_serve(
        controller,
        truth.plant,
        sp,
        folder,
        disturbances=Disturbances(noise_std=NOISE, **steps),
        seed=seed,
        run=run,
    )
    frame = pd.read_csv(log)
    flagged = frame.index[frame["status"].str.contains("model_drift")]
    changes = np.flatnonzero(np.diff(sp)) + 1
    return log, (int(flagged[0]) if len(flagged) else None), int(changes[1])


def reidentify(log: Path, out: Path) -> tuple[dict, str]:
    """``procrl.identify`` on the log: its report and the command it prints."""
    result = subprocess.run(
        [sys.executable, "-m", "procrl.identify", f"data={log}", f"out={out}"],
        capture_output=True,
        text=True,
        check=False,
    )
    if result.returncode:
        raise RuntimeError(f"identify failed on {log}: {result.stderr.strip()}")
    command = result.stdout.strip().splitlines()[-1]
    return json.loads((out / "identification.json").read_text()), command


def fine_tune(command: str, run_dir: Path, overrides: list[str]) -> dict:
    """The printed command (and ``overrides``) into ``run_dir``: its wall clock and its
    frames."""
    if not (run_dir / METRICS_FILE).is_file():
        args = [sys.executable, *shlex.split(command)[1:], *overrides]  # "python": this one
        args += [f"run_dir={run_dir}", "train.progress=false"]
        started = time.perf_counter()
        result = subprocess.run(args, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - started
        if result.returncode:
            raise RuntimeError(f"fine-tune failed: {result.stderr.strip()[-2000:]}")
        (run_dir / "wall_s.txt").write_text(f"{wall:.1f}\n")
    metrics = json.loads((run_dir / METRICS_FILE).read_text())
    return {
        "wall_s": float((run_dir / "wall_s.txt").read_text()),
        "loop_s": metrics["wall_time_s"],
        "frames": metrics["frames"],
        "shipped_at": metrics["best"]["frames"],
    }


def judge(fine_run: Path, deployed: Path, truth: Truth) -> tuple[dict, dict]:
    """Per condition, every controller's mean return on ``truth``; the offsets at rest."""
    cfg = load_run_config(fine_run / CONFIG_FILE)
    identified = make_plant(cfg.plant)
    fine, old = Controller.load(fine_run), Controller.load(deployed)
    retuned, old_gains = recorded_gains(fine_run), recorded_gains(deployed)
    bounds = (identified.u_min, identified.u_max)
    pi = PIController(retuned["kp"], retuned["ki"], *bounds)
    others = {DEPLOYED: old, DEPLOYED_PI: PIController(old_gains["kp"], old_gains["ki"], *bounds)}
    protocols, _ = conditions(cfg, truth, 0.0)
    rows = {}
    for name in CONDITIONS:
        report, _ = compare(
            fine,
            truth.plant,
            protocols[name],
            pi=pi,
            simc=simc_pi(identified),
            others=others,
            optimum_horizon=30 if name == "constant" else None,
        )
        rows[name] = {k: c["mean"]["return"] for k, c in report["controllers"].items()}
    offsets = {}
    for name, protocol in rest_conditions(protocols, truth).items():
        report, _ = compare(fine, truth.plant, protocol, optimum_horizon=None)
        offsets[name] = report["controllers"][RL]["mean"]["ss_err"]
    return rows, offsets


def nominal_flags(onnx: Path, run: Path, folder: Path, samples: int, seed: int) -> int:
    """Samples flagged on the nominal plant, with an output step and a load step."""
    rng = np.random.default_rng(1000 + seed)
    steps = {
        "output_step": (int(rng.integers(samples // 4, samples // 2)), 1.0),
        "load_step": (int(rng.integers(samples // 2, 3 * samples // 4)), 1.4),
    }
    log, _, _ = run_loop(onnx, run, drifted(1.0, 1.0, 0), folder, samples, seed, **steps)
    frame = pd.read_csv(log)
    return int(frame["status"].str.contains("model_drift").sum())


def cells_of(texts: list[str]) -> list[tuple[float, float, int]]:
    """``all``, ``corners``, or cells as ``gain,time_constant,dead_time``."""
    cells = []
    for text in texts:
        if text in ("all", "corners"):
            cells += CELLS if text == "all" else CORNERS
            continue
        g, t, d = text.split(",")
        cells.append((float(g), float(t), int(d)))
    return cells


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument(
        "--run",
        type=Path,
        nargs="+",
        required=True,
        help="the deployed default's run dirs, one per seed",
    )
    parser.add_argument("--cells", nargs="+", default=["all"])
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--nominal-samples", type=int, default=20000)
    parser.add_argument("--markdown", type=Path)
    parser.add_argument(
        "--overrides",
        nargs="*",
        default=[],
        help="added to the printed fine-tune command (e.g. init_gain=false)",
    )
    parser.add_argument(
        "--arm",
        default="fine_tune",
        help="the fine-tune's folder name in each cell's (one per arm)",
    )
    args = parser.parse_args()
    lines = [
        "| cell | seed | first flag (after 2nd change) | K error | θ (true) | fine-tune frames, s "
        "| from optimum | ahead of deployed PI, re-tuned PI, SIMC (4 conditions) "
        "| vs deployed | offset at rest |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    detail = [
        "| cell | seed | condition | " + " | ".join((RL, *REFERENCES, OPTIMUM)) + " |",
        "|---|---|---|" + "---|" * (len(REFERENCES) + 2),
    ]
    for run in args.run:
        run = run.resolve()
        seed = int(load_run_config(run / CONFIG_FILE).seed)  # the deployed default's seed
        onnx = run / ONNX_FILE
        if not onnx.is_file():
            export(run)
        for cell in cells_of(args.cells):
            truth = drifted(*cell)
            folder = args.out / f"seed{seed}" / name_of(cell)
            log, flag, second = run_loop(onnx, run, truth, folder / "serve", args.samples, seed)
            report, command = reidentify(log, folder / "identify")
            k_error = 100 * (report["parameters"]["gain"] / truth.gain - 1)
            theta = report["parameters"]["dead_time"]
            tuned = fine_tune(command, folder / args.arm, args.overrides)
            rows, offsets = judge(folder / args.arm, run, truth)
            ahead = sum(
                rows[c][RL] > max(rows[c][DEPLOYED_PI], rows[c][PI], rows[c][SIMC])
                for c in CONDITIONS
            )
            gap = (
                100
                * (rows["constant"][OPTIMUM] - rows["constant"][RL])
                / abs(rows["constant"][OPTIMUM])
            )
            better = sum(rows[c][RL] > rows[c][DEPLOYED] for c in CONDITIONS)
            flag_text = "-" if flag is None else f"{flag} ({flag - second:+d})"
            lines.append(
                f"| {name_of(cell)} | {seed} | {flag_text} | {k_error:+.1f} % | "
                f"{theta:.2f} ({truth.dead_time}) | {tuned['frames']}, {tuned['wall_s']:.0f} "
                f"(loop {tuned['loop_s']:.0f}) | {gap:.1f} % | {ahead}/4 | {better}/4 | "
                f"{max(offsets.values()):.4f} |"
            )
            for c in CONDITIONS:
                cells = [rows[c][RL], *(rows[c][k] for k in REFERENCES), rows[c].get(OPTIMUM)]
                shown = " | ".join("" if v is None else f"{v:.2f}" for v in cells)
                detail.append(f"| {name_of(cell)} | {seed} | {c} | {shown} |")
            print(lines[-1], flush=True)
        if args.nominal_samples:
            flags = nominal_flags(
                onnx, run, args.out / f"seed{seed}" / "nominal", args.nominal_samples, seed
            )
            lines.append(
                f"| nominal ({args.nominal_samples} samples, output and load step) | {seed} | "
                f"{flags} samples flagged | | | | | | | |"
            )
            print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n\nReturns per condition (the drifted plant, no noise):\n\n"
    text += "\n".join(detail) + "\n"
    print(text)
    if args.markdown:
        args.markdown.write_text(text)


if __name__ == "__main__":
    main()
