"""A historian export in, a controller in the plant's units out, judged on the true process.

What it measures
    A true process ``0.8 e^{-3.5 s} / (15 s + 1)`` (actuator 0–100 % around OP 40 %, PV
    60.3) logged as a historian exports it: ``Timestamp,FIC101.OP,FIC101.PV`` with ISO
    date-times, a step test of ``--samples`` samples with noise of ``--noise`` of the
    PV's span. ``procrl.identify`` reads it as exported; the command it prints trains
    the controller (``--seed``; ``--run`` reuses a trained run). The shipped controller,
    loaded by ``Controller.load`` (the PV and the set-point in, the OP out), is then
    driven on the **true** process in its units, and beside it the same weights driven
    in deviations from the identified operating point. Printed:

    * ``units``: the largest ``|u_plant - (u_deviation + OP)|`` over every sample of
      every condition (the target: 1e-9);
    * ``bumpless``: the first input written when the loop starts, by ``procrl.serve``'s
      supervisor (``start=bumpless``), on the plant at rest at OP 40 % with the set-point
      at the PV, and its distance from the OP the plant holds;
    * per condition, the largest steady-state error ``|sp - y|`` (the last 30 samples of
      each episode or, for changes, of each held set-point): constant set-points across
      the trained range (400 samples), set-point changes (four values of the trained
      range held 150 samples each, ten time constants), an unmeasured output step of a
      tenth of the trained range and a load step of 5 % on the input, both at sample 150
      of 400 (the target: below 0.01, offset-free).

How to run
    ``python benchmarks/engineering_units.py --out outputs/results/units`` (one training
    by the printed command: 6–7 minutes on 2 cores alone); ``--run <run dir>`` judges
    a trained one.
"""

from __future__ import annotations

import argparse
import copy
import csv
import datetime
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

from procrl.identification.example import simulate
from procrl.plant.spec import PlantSpec
from procrl.rl.controller import Controller
from procrl_runtime import OperatingPoint
from procrl_runtime.supervisor import Reading, Supervisor

U0, Y0, U_MIN, U_MAX = 40.0, 60.3, 0.0, 100.0  # the true operating point and actuator [%]
FRACTIONAL_DEAD_TIME = 0.5  # the true dead time is 3.5 s: half a sample beyond the delay
STEPS, SS = 400, 30  # episode length and the samples of its steady state
HOLD = 150  # samples each set-point of a change schedule holds: 10 time constants


def historian_export(path: Path, samples: int, noise: float, seed: int) -> Path:
    """The step test as a historian writes it: ISO date-times and tag names."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(25.0, 60.0, size=-(-samples // 60)), 60)[:samples]
    u[:60] = U0
    clean = Y0 + simulate(true_plant(), u - U0)
    y = clean + rng.normal(0.0, noise * float(np.ptp(clean)), samples)
    start = datetime.datetime(2026, 12, 1, 8, 0, 0)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["Timestamp", "FIC101.OP", "FIC101.PV"])
        for k in range(samples):
            stamp = (start + datetime.timedelta(seconds=k)).isoformat(sep=" ")
            writer.writerow([stamp, f"{u[k]:.3f}", f"{y[k]:.4f}"])
    return path


def true_plant() -> PlantSpec:
    """The true process sampled every second, its dead time 3.5 s (modified z-transform)."""
    from procrl.identification.models import LagModel

    num, den, delay = LagModel(
        gain=0.8, time_constants=(15.0,), dead_time=3.0 + FRACTIONAL_DEAD_TIME, dt=1.0
    ).discrete()
    return PlantSpec(num=list(num[1:]), den=list(den), dt=1.0, delay=delay, u_min=-40, u_max=60)


def identify_and_train(out: Path, args: argparse.Namespace) -> Path:
    data = historian_export(out / "historian.csv", args.samples, args.noise, args.record_seed)
    words = [sys.executable, "-m", "procrl.identify", f"data={data}", "time=Timestamp"]
    words += ["u=FIC101.OP", "y=FIC101.PV", f"u_min={U_MIN:g}", f"u_max={U_MAX:g}"]
    done = subprocess.run(
        [*words, f"out={out / 'model'}"], capture_output=True, text=True, check=True
    )
    print(done.stdout.strip())
    command = shlex.split(done.stdout.strip().splitlines()[-1])
    run = out / f"run_{args.seed}"
    if not (run / "metrics.json").is_file():
        command[0] = sys.executable
        train = [*command, f"seed={args.seed}", f"hydra.run.dir={run}", "train.progress=false"]
        with (out / f"run_{args.seed}.log").open("w") as log:
            subprocess.run(train, stdout=log, stderr=subprocess.STDOUT, check=True, cwd="/")
    return run


def closed_loop(
    ctrl: Controller,
    twin: Controller,
    point: OperatingPoint,
    schedule: list[float],
    *,
    output_step: float = 0.0,
    load_step: float = 0.0,
    at: int = 150,
) -> tuple[np.ndarray, np.ndarray, float]:
    """One episode on the true process in the plant's units (``ctrl``) with the same
    weights in deviations (``twin``) beside it on the same measurements: the PV, the
    set-points and the largest ``|u - (u_twin + OP)|``."""
    a, b, c, _ = true_plant().state_space()  # strictly proper: y_t = C x_t
    x = np.zeros(a.shape[0])
    ctrl.reset()
    twin.reset()
    ys, worst = [], 0.0
    for t, sp in enumerate(schedule):
        y = Y0 + float(c[0] @ x) + (output_step if t >= at else 0.0)
        u = ctrl.step(y=y, setpoint=sp)
        u_twin = twin.step(y=y - point.y, setpoint=sp - point.y) + point.u
        worst = max(worst, abs(u - u_twin))
        applied = min(max(u + (load_step if t >= at else 0.0), U_MIN), U_MAX)
        x = a @ x + b[:, 0] * (applied - U0)
        ys.append(y)
    return np.asarray(ys), np.asarray(schedule), worst


def steady_errors(y: np.ndarray, sp: np.ndarray) -> float:
    """The largest mean ``|sp - y|`` over the last ``SS`` samples of each held set-point."""
    ends = [*np.flatnonzero(np.diff(sp)) + 1, sp.size]
    return max(float(np.mean(np.abs(sp[e - SS : e] - y[e - SS : e]))) for e in ends)


def bumpless_first_write(run: Path) -> float:
    """The first input serve's supervisor writes on the plant at rest at OP 40 %."""
    from procrl_runtime import OnnxController

    ctrl = OnnxController.load(run)  # exported by main
    supervisor = Supervisor(
        ctrl, y_range=(0.0, 200.0), setpoint_range=ctrl.setpoint_range, u_start=U0
    )
    decision = supervisor.decide(Reading(y=Y0, setpoint=Y0, u=U0))
    return float(decision.u)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/results/units"))
    parser.add_argument("--run", type=Path, default=None, help="a trained run to judge")
    parser.add_argument("--seed", type=int, default=0, help="the training's seed")
    parser.add_argument("--record-seed", type=int, default=0, help="the step test's noise")
    parser.add_argument("--samples", type=int, default=1500)
    parser.add_argument("--noise", type=float, default=0.01)
    args = parser.parse_args()
    args.out = args.out.resolve()  # the training runs from / (the printed command works anywhere)
    args.out.mkdir(parents=True, exist_ok=True)
    run = args.run or identify_and_train(args.out, args)
    ctrl = Controller.load(run)
    point = ctrl.operating_point
    twin = copy.deepcopy(ctrl)
    twin.operating_point, twin._point = None, OperatingPoint()  # the weights in deviations
    print(f"run {run}: {point}; the controller's limits {ctrl.u_min:g} … {ctrl.u_max:g}")
    from procrl_runtime import OnnxController

    if not (run / "controller.onnx").is_file():
        subprocess.run([sys.executable, "-m", "procrl.export", f"run={run}"], check=True)
    low, high = OnnxController.load(run).setpoint_range
    span = high - low
    constant = [low + f * span for f in (0.15, 0.35, 0.5, 0.65, 0.85)]
    middle = low + 0.5 * span
    conditions = {
        "constant": [([sp] * STEPS, {}) for sp in constant],
        "changes": [
            (np.repeat([low + f * span for f in schedule], HOLD).tolist(), {})
            for schedule in ((0.3, 0.8, 0.2, 0.6), (0.7, 0.25, 0.9, 0.4))
        ],
        "output_step": [([middle] * STEPS, {"output_step": 0.1 * span})],
        "load_step": [([middle] * STEPS, {"load_step": 5.0})],
    }
    worst_units = 0.0
    print("| condition | episodes | worst steady-state error | offset-free (< 0.01) |")
    print("|---|---|---|---|")
    for name, episodes in conditions.items():
        errors = []
        for schedule, disturbance in episodes:
            y, sp, worst = closed_loop(ctrl, twin, point, schedule, **disturbance)
            worst_units = max(worst_units, worst)
            errors.append(steady_errors(y, sp))
        print(f"| {name} | {len(episodes)} | {max(errors):.4f} | {max(errors) < 0.01} |")
    print(f"units: max |u_plant - (u_deviation + OP)| = {worst_units:.3g} (target 1e-9)")
    first = bumpless_first_write(run)
    print(
        f"bumpless: first write {first:.4f} % on the plant at rest at OP {U0:g} % "
        f"(|first - OP| = {abs(first - U0):.3g})"
    )


if __name__ == "__main__":
    main()
