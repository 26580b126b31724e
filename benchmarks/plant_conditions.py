"""Trained controllers of the Wood–Berry column or the CSTR against their decentralised
PI and the receding-horizon optimum, condition by condition, over seeds.

What it measures
    For every run directory given (one per seed, trained on the same plant), the shipped
    ``controller.pt``, the PI the run recorded and the optimum (computed once: it does
    not depend on the seed) on the run's held-out test set-points under four conditions:

    * ``constant``: the test's constant set-point vectors, from the start;
    * ``changes``: the test's schedules, each change moving one output while the others
      are held;
    * ``disturbance``: the constant set-points with an unmeasured step on every output
      at sample 100 (``--output-step``, in units of the outputs' scale) and one on the
      applied input at sample 60 (``--input-step``, in units of the input's scale); or,
      for an ODE plant, one condition per ``--load NAME=SIZE``: a step of ``SIZE`` on
      its parameter ``NAME`` at sample 100 (e.g. ``--load feed_temperature=2
      --load feed_concentration=-0.035`` on the CSTR);
    * ``noise``: the constant set-points with Gaussian noise on the measured outputs
      (``--noise``, in units of the outputs' scale).

    Per condition: the mean return (the reward's scaled units) of procrl, the PI and the
    optimum (mean ± 95 % t-interval over seeds for procrl), how many seeds beat the PI,
    procrl's share of the way from the PI to the optimum (``(R - R_PI) / (R_opt -
    R_PI)``, 50 % is halfway), and the worst steady-state error of procrl and the PI
    (scaled units; the mean ``|sp - y|`` over an episode's last 30 samples); then each
    seed's return and worst steady-state error.

How to run
    ``python benchmarks/plant_conditions.py outputs/results/woodberry/{0,1,2}`` and
    ``python benchmarks/plant_conditions.py outputs/results/cstr/{0,1,2} --noise 0.1
    --load feed_temperature=2 --load feed_concentration=0.035 --load
    feed_concentration=-0.035`` (minutes; the CSTR's optimum takes longest).
    ``--markdown FILE`` also writes the table there. ``--trim-band B`` and
    ``--mismatch-filter T`` run every controller inside the internal model with that
    trim band or mismatch filter instead of the one it was trained with (the rest kept,
    its model too), ``--model-aux`` with the window's ``y_aux`` from its nonlinear model,
    as ``procrl.evaluate structure=internal_model structure.trim_band=B
    structure.mismatch_filter=T`` does.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy import stats

from procrl.baselines.decentralised import recorded_decentralised_pi, tune_decentralised_pi
from procrl.baselines.reference import OPTIMUM, PI, RL
from procrl.config import build, load_run_config
from procrl.files import CONFIG_FILE
from procrl.plant.build import make_plant, make_protocols
from procrl.plant.protocol import Protocol
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl.reports.comparison import compare
from procrl.rl.controller import Controller
from procrl_runtime import ODEModel


def conditions(test: Protocol, plant, args: argparse.Namespace) -> dict[str, Protocol]:
    constant = [s for s in test.setpoints if not _is_schedule(s, plant.n_y)]
    schedules = [s for s in test.setpoints if _is_schedule(s, plant.n_y)]
    scale_y, scale_u = float(plant.y_scale[0]), float(plant.u_scale[0])
    base = replace(test, setpoints=constant, figure_episodes=[0])
    return {
        "constant": base,
        "changes": replace(test, setpoints=schedules, figure_episodes=[0]),
        **(
            {
                f"{load} {size:+g}": replace(
                    base, name="disturbance", load=load, load_size=size, load_time=100
                )
                for load, size in args.load
            }
            if args.load
            else {
                "disturbance": replace(
                    base,
                    name="disturbance",
                    disturbance_size=args.output_step * scale_y,
                    disturbance_time=100,
                    input_disturbance_size=args.input_step * scale_u,
                    input_disturbance_time=60,
                )
            }
        ),
        "noise": replace(base, name="noise", noise_std=args.noise * scale_y),
    }


def _load(text: str) -> tuple[str, float]:
    name, equals, size = text.partition("=")
    try:
        if not (name and equals):
            raise ValueError
        return name, float(size)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--load takes NAME=SIZE (e.g. feed_temperature=2), got {text!r}"
        ) from None


def _is_schedule(value, n_y: int) -> bool:
    if n_y == 1:
        return isinstance(value, list)
    return isinstance(value, list) and isinstance(value[0], list)


def interval(values: list[float]) -> str:
    mean = float(np.mean(values))
    if len(values) < 2 or np.std(values) == 0:
        return f"{mean:.2f} ± 0.00"
    half = stats.t.ppf(0.975, len(values) - 1) * stats.sem(values)
    return f"{mean:.2f} ± {half:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--output-step", type=float, default=0.3)
    parser.add_argument("--input-step", type=float, default=0.1)
    parser.add_argument("--noise", type=float, default=0.02)
    parser.add_argument(
        "--load",
        action="append",
        type=_load,
        default=[],
        metavar="NAME=SIZE",
        help="a step of SIZE on the ODE parameter NAME at sample 100 (repeat for more)",
    )
    parser.add_argument("--markdown", type=Path, default=None)
    parser.add_argument("--trim-band", type=float, default=None, help="the trim band to run with")
    parser.add_argument("--mismatch-filter", type=float, default=None, help="its filter [samples]")
    parser.add_argument(
        "--model-aux", action="store_true", help="the window's y_aux from the nonlinear model"
    )
    args = parser.parse_args()
    run_cfg = load_run_config(args.runs[0] / CONFIG_FILE)
    plant = make_plant(run_cfg.plant)
    validation, test = make_protocols(plant, build(run_cfg.setpoint))
    rows, seeds = [], []
    for name, protocol in conditions(test, plant, args).items():
        returns, pi_return, optimum_return, ss = [], None, None, {RL: [], PI: []}
        for k, run in enumerate(args.runs):
            controller = Controller.load(run)
            if args.trim_band is not None or args.mismatch_filter is not None or args.model_aux:
                trained = controller.model
                spec = StructureSpec(
                    model="nonlinear" if isinstance(trained, ODEModel) else "linearised",
                    model_aux=args.model_aux or bool(getattr(trained, "model_aux", False)),
                    trim_gain=trained.trim_gain,
                    trim_band=trained.trim_band if args.trim_band is None else args.trim_band,
                    mismatch_filter=trained.mismatch_filter
                    if args.mismatch_filter is None
                    else args.mismatch_filter,
                )
                controller.model = make_internal_model(plant, spec)
            pi = recorded_decentralised_pi(run, plant) or tune_decentralised_pi(
                plant, validation.setpoints
            )
            report, _ = compare(
                controller, plant, protocol, pi=pi, optimum_horizon=30 if k == 0 else None
            )
            means = {label: c["mean"] for label, c in report["controllers"].items()}
            returns.append(means[RL]["return"])
            pi_return = means[PI]["return"] if pi_return is None else pi_return
            if k == 0:
                optimum_return = means[OPTIMUM]["return"]
            for label in (RL, PI):
                ss[label].append(max(report["controllers"][label]["episodes"]["ss_err"]))
            print(
                f"  {name} {run}: procrl {returns[-1]:.3f}, PI {means[PI]['return']:.3f}",
                flush=True,
            )
        ahead = sum(r > pi_return for r in returns)
        share = [(r - pi_return) / (optimum_return - pi_return) for r in returns]
        rows.append(
            f"| {name} | {interval(returns)} | {pi_return:.2f} | {optimum_return:.2f} | "
            f"{ahead} of {len(returns)} | {100 * min(share):.0f}–{100 * max(share):.0f} % | "
            f"{max(ss[RL]):.4f} | {max(ss[PI]):.4f} |"
        )
        seeds.append(
            f"| {name} | {', '.join(f'{r:.2f}' for r in returns)} | "
            f"{', '.join(f'{e:.4f}' for e in ss[RL])} | {max(ss[PI]):.4f} |"
        )
    header = (
        "| condition | procrl return | PI | optimum | seeds ahead of PI | PI → optimum "
        "| worst ss err procrl | worst ss err PI |\n|---|---|---|---|---|---|---|---|"
    )
    by_seed = (
        "| condition | procrl return by seed | worst ss err by seed | worst ss err PI |\n"
        "|---|---|---|---|"
    )
    table = "\n".join([header, *rows, "", by_seed, *seeds])
    print(table)
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(table + "\n")


if __name__ == "__main__":
    main()
