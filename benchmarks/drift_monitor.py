"""The drift monitor's detection delay and false alarms, in a simulated loop.

What it measures
    The paper plant in closed loop, with measurement noise of ``--noise`` (1 % of the
    set-points' span) and an operator's set-point changes: at rest for 50 samples, then
    an integer set-point in 0 … 5 held 100–250 samples each. The controller is the PI
    tuned on the nominal plant, or with ``--run`` a trained controller (its own
    internal model and monitor); the monitor (``procrl_runtime.DriftMonitor``) runs
    beside the nominal model on the input applied. Printed:

    * per drifted cell (the grid's corners: gain × 0.75 / 1.25, time constant × 0.7 /
      1.3, dead time ± 1 sample; gain × 0.8 and × 1.25 alone; dead time + 1 and time
      constant × 1.3 alone), per seed, the sample of the first flag and the set-point
      change it follows (``second``: the second response; ``-``: no flag in
      ``--samples``);
    * on the nominal plant, ``--nominal-samples`` samples per seed with an output step
      of 1 and a load step of 1.4 (10 % of the input the set-points need) at random
      times, and again with each placed 3 samples after a set-point change: the flags.

How to run
    ``python benchmarks/drift_monitor.py [--seeds 0 1 2 3 4] [--run <run dir>]``:
    seconds with the PI, a minute or two with a trained controller.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from procrl.baselines.pi import tune_pi
from procrl.deploy.simulation import operator_setpoints
from procrl.plant.spec import PlantSpec
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl.rl.controller import Controller
from procrl_runtime import DriftMonitor

PAPER = PlantSpec(num=[0.05], den=[1.0, -0.86, 0.0, 0.0], dt=1.0, u_min=-10.0, u_max=30.0)
CORNERS = [(g, t, d) for g in (0.75, 1.25) for t in (0.7, 1.3) for d in (-1, 1)]
CELLS = [*CORNERS, (0.8, 1.0, 0), (1.25, 1.0, 0), (1.0, 1.0, 1), (1.0, 1.3, 0)]


def run_loop(truth: PlantSpec, sp: np.ndarray, noise: float, rng, controller=None, **steps):
    """The flags of every sample: the loop on ``truth``, its monitor on the nominal model.
    ``steps``: ``load=(t, size)``, ``output_step=(t, size)``."""
    # the true plant stepped by its own state space (what the internal model runs)
    plant = make_internal_model(truth, StructureSpec())
    if controller is None:
        model = make_internal_model(PAPER, StructureSpec())
        pi = tune_pi(PAPER)
        monitor = DriftMonitor.for_model(model, noise_std=noise)
    else:
        controller.reset()
        model, monitor = controller.model, controller.drift
    load, output_step = steps.get("load"), steps.get("output_step")
    flags, u = np.zeros(sp.size, dtype=bool), 0.0
    for t in range(sp.size):
        extra = load[1] if load and t >= load[0] else 0.0
        y = plant.y_model + rng.normal(0.0, noise)  # before u_t acts: strictly proper
        y += output_step[1] if output_step and t >= output_step[0] else 0.0
        if controller is None:
            flags[t] = monitor.update(y=y, y_model=model.y_model, setpoint=sp[t])
            u = pi.step(y=y, setpoint=sp[t])
            model.hold(u)
        else:
            u = controller.step(y=y, setpoint=sp[t])
            flags[t] = monitor.flagged
        plant.hold(u + extra)
    return flags


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--noise", type=float, default=0.05)
    parser.add_argument("--samples", type=int, default=1500)
    parser.add_argument("--nominal-samples", type=int, default=20_000)
    parser.add_argument("--run", help="a trained run: its controller instead of the PI")
    args = parser.parse_args()
    controller = Controller.load(args.run) if args.run else None
    if controller is not None and controller.drift is None:
        raise SystemExit(f"{args.run}: its controller has no internal model to monitor")
    who = f"the controller of {args.run}" if args.run else "the PI tuned on the nominal plant"
    print(f"drift monitor, {who}, noise {args.noise:g}")
    started = time.perf_counter()
    print("| gain | time constant | dead time | first flag (second set-point change), per seed |")
    print("|---|---|---|---|")
    for gain, lag, delay in CELLS:
        truth = PAPER.perturbed(gain=gain, time_constant=lag, delay=delay)
        found = []
        for seed in args.seeds:
            rng = np.random.default_rng(seed)
            sp = operator_setpoints(args.samples, 0, 5, rng)
            second = int((np.flatnonzero(np.diff(sp)) + 1)[1])
            flags = run_loop(truth, sp, args.noise, rng, controller)
            found.append(f"{int(np.argmax(flags))} ({second})" if flags.any() else f"- ({second})")
        print(f"| ×{gain:g} | ×{lag:g} | {delay:+d} | {', '.join(found)} |")
    alarms, samples = 0, 0
    for seed in args.seeds:
        rng = np.random.default_rng(1000 + seed)
        sp = operator_setpoints(args.nominal_samples, 0, 5, rng)
        changes = np.flatnonzero(np.diff(sp)) + 1
        placed = [
            {"load": (int(rng.integers(1000, sp.size - 1000)), 1.4),
             "output_step": (int(rng.integers(1000, sp.size - 1000)), 1.0)},
            {"load": (int(changes[5]) + 3, 1.4), "output_step": (int(changes[9]) + 3, 1.0)},
        ]  # fmt: skip
        for steps in placed:
            flags = run_loop(PAPER, sp, args.noise, rng, controller, **steps)
            alarms += int(flags.any())
            samples += sp.size
    print(
        f"nominal plant: flagged in {alarms} of {2 * len(args.seeds)} runs, {samples} samples "
        f"in all (an output step and a load step in each, at random or 3 samples after a "
        f"set-point change) · {time.perf_counter() - started:.0f} s"
    )


if __name__ == "__main__":
    main()
