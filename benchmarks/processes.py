"""Processes users have, from a noisy step test to a controller judged on the true process.

What it measures
    Eight first-order processes with dead time (FOPDT, :data:`PROCESSES`) that together
    span θ/τ of 0.1, 0.3, 0.6 and 1.0, dead times of 1.5 to 8 samples (fractional ones
    among them), time constants of 5 to 30 samples and actuator spans of 2 to 20 times
    the input the set-points need. Each has an actuator of 0–100 % and rests at OP 40 %,
    PV 50. For each: a step test around the operating point (the input moved over
    ``100 / span_ratio`` %, noise of ``--noise`` of the output's swing), ``procrl.identify``
    on it (its default model), then for each seed a training by the command identify
    prints with each variant's overrides (``printed``: none). Every shipped controller
    is run, in the deviations it was trained in, on the **true** process beside the PI
    tuned on the identified model, the SIMC PI of the identified FOPDT and the optimum
    that knows the true process, on:

    * ``constant``: 6 constant set-points drawn in the identified set-point range, 200
      samples from rest;
    * ``changes``: 2 schedules of 4 set-points, 50 samples each;
    * ``output_step``: the constant set-points, an unmeasured output step of 20 % of the
      set-point range at sample 100;
    * ``load_step``: the same with a step of 10 % of the needed input on the applied
      input at sample 60;
    * ``noise``: the constant set-points with measurement noise of the fit's residual std.

    On a process slower than ``τ + θ = 20`` samples every length, hold and step time
    is stretched by ``(τ + θ) / 20``: each loop gets the same time to settle.

    The table: per process, variant and condition each seed's mean return, the PIs' and
    the optimum's, the gaps of the seeds' mean (% of their return), the seeds ahead of
    both PIs and the worst steady-state error (``benchmarks/identified_plant.py``'s: the
    last 30 samples of each episode, or of each held set-point, where a slow loop may
    still be settling); then each seed's offset at rest: the largest ``|sp - y|`` over
    the last 30 samples of the constant set-points, the output step and the load step
    run on for ``20 (τ + θ)`` samples (at least 400) after their last change.

How to run
    ``python benchmarks/processes.py --out outputs/results/processes --seeds 0``
    trains what its folder lacks (``--parallel`` at a time; 5–10 min each on a 2-core
    CPU), then judges; ``--processes`` picks some, ``--variants`` the arms
    (``printed``: the default, every input in flight; ``paper_window``: the paper's two
    past inputs; ``predict``: the prediction over the dead time with two; ``window``:
    ``⌈θ⌉ + 1`` past inputs; ``predict_window``: both; ``neighbours``: the prediction
    trained with the dead time ±1 sample; ``explore``: the prediction with the
    exploration noise scaled to the input the set-points need; ``reward_fixed``: the
    paper plant's reward scale 0.1 whatever the set-points' span), ``--noise`` the record's,
    ``--markdown FILE`` writes the table there too.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from identified_plant import table, train_all

from procrl.baselines.pi import tune_pi
from procrl.baselines.reference import RL
from procrl.baselines.simc import simc_pi
from procrl.config import load_run_config
from procrl.files import CONFIG_FILE
from procrl.identification.example import simulate
from procrl.identification.models import LagModel
from procrl.plant.build import make_operating_point, make_plant
from procrl.plant.protocol import range_protocols
from procrl.plant.spec import PlantSpec
from procrl.reports.comparison import compare
from procrl.rl.controller import Controller

U_MIN, U_MAX, U0, Y0 = 0.0, 100.0, 40.0, 50.0  # the actuator [%] and the operating point


@dataclass(frozen=True)
class Process:
    gain: float  # [PV unit / %]
    time_constant: float  # τ [samples]
    dead_time: float  # θ [samples]
    span_ratio: float  # the actuator's span over the input the set-points need

    def plant(self) -> PlantSpec:
        """The true process in deviations from the operating point, sampled every 1."""
        num, den, delay = LagModel(
            gain=self.gain, time_constants=(self.time_constant,), dead_time=self.dead_time, dt=1.0
        ).discrete()
        return PlantSpec(
            num=list(num[1:]),
            den=list(den),
            dt=1.0,
            delay=delay,
            u_min=U_MIN - U0,
            u_max=U_MAX - U0,
        )


PROCESSES = {  # θ/τ: 0.1, 0.3, 0.6, 1.0 twice each
    "lag20_dead2": Process(gain=1.0, time_constant=20.0, dead_time=2.0, span_ratio=5.0),
    "lag30_dead3": Process(gain=1.5, time_constant=30.0, dead_time=3.0, span_ratio=20.0),
    "lag15_dead4.5": Process(gain=0.8, time_constant=15.0, dead_time=4.5, span_ratio=10.0),
    "lag12_dead3.6": Process(gain=0.35, time_constant=12.0, dead_time=3.6, span_ratio=4.0),
    "lag10_dead6": Process(gain=2.0, time_constant=10.0, dead_time=6.0, span_ratio=3.0),
    "lag5_dead3": Process(gain=1.2, time_constant=5.0, dead_time=3.0, span_ratio=8.0),
    "lag8_dead8": Process(gain=0.5, time_constant=8.0, dead_time=8.0, span_ratio=2.0),
    "lag5_dead5": Process(gain=0.7, time_constant=5.0, dead_time=5.0, span_ratio=12.0),
}
# the paper's plant 0.05 z^-3 / (1 - 0.86 z^-1): an FOPDT sampled by zero-order hold
PAPER = Process(
    gain=0.05 / 0.14, time_constant=-1.0 / math.log(0.86), dead_time=2.0, span_ratio=40 / 14
)
CHOICES = {**PROCESSES, "paper": PAPER}  # --processes paper: identified from its own record
VARIANTS = {  # overrides on the printed command (the default: every input in flight)
    "printed": [],
    "paper_window": ["state.d_a=2"],  # the paper's two past inputs
    "predict": ["structure.predict=true"],  # ŷ(t+h|t) and the paper's two past inputs
    "window": ["state.d_a={window}"],  # ⌈θ⌉ + 1 past inputs
    "predict_window": ["structure.predict=true", "state.d_a={window}"],
    "neighbours": ["structure.predict=true", "plant.randomize.delay=[-1,1]"],
    # the paper plant's reward scale whatever the set-points' span (the default: 0.5 / span)
    "reward_fixed": ["algo.reward_scale=0.1"],
    # the exploration noise against the input the set-points need, as on the paper plant
    "explore": [
        "structure.predict=true",
        "exploration.sigma_init={sigma_init}",
        "exploration.sigma_end={sigma_end}",
    ],
}
PAPER_SPAN_PER_NEED = 40.0 / (5.0 / (0.05 / 0.14))  # its actuator over its set-points' input


def scaled(folder: Path) -> dict[str, str]:
    """The arms' values scaled to the identified set-points as the paper plant's are to
    its own: σ (0.05, 0.005 of the actuator span) to the input swing they need."""
    report = json.loads((folder / "model" / "identification.json").read_text())
    low, high = report["setpoints"]["low"], report["setpoints"]["high"]
    need = (high - low) / abs(report["parameters"]["gain"])
    share = min(1.0, PAPER_SPAN_PER_NEED * need / (U_MAX - U_MIN))
    return {
        "sigma_init": f"{0.05 * share:.4g}",
        "sigma_end": f"{0.005 * share:.4g}",
    }


def step_test(process: Process, path: Path, noise: float, seed: int) -> Path:
    """A record around the operating point: the OP held at random levels within
    ``100 / span_ratio`` % for 4 time constants (at least 40 samples) each, 25 levels;
    the PV with Gaussian noise of ``noise`` of its swing."""
    rng = np.random.default_rng(seed)
    hold = max(40, int(4 * process.time_constant))
    swing = (U_MAX - U_MIN) / process.span_ratio
    u = np.repeat(U0 + swing * rng.uniform(-0.5, 0.5, size=25), hold)
    u[:hold] = U0
    clean = Y0 + simulate(process.plant(), u - U0)
    y = clean + rng.normal(0.0, noise * float(np.ptp(clean)), u.size)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["t", "OP", "PV"])
        writer.writerows([k, f"{u[k]:.3f}", f"{y[k]:.4f}"] for k in range(u.size))
    return path


def identify(name: str, folder: Path, noise: float, seed: int) -> str:
    """The step test of ``name``, identified; the printed train command."""
    saved = folder / "train_command.txt"
    if saved.is_file():
        return saved.read_text().strip()
    folder.mkdir(parents=True, exist_ok=True)
    data = step_test(CHOICES[name], folder / "step_test.csv", noise, seed)
    words = [sys.executable, "-m", "procrl.identify", f"data={data}", "time=t", "u=OP", "y=PV"]
    words += [f"u_min={U_MIN:g}", f"u_max={U_MAX:g}", f"out={folder / 'model'}"]
    done = subprocess.run(words, capture_output=True, text=True, check=True)
    print(done.stdout.strip())
    command = done.stdout.strip().splitlines()[-1]
    saved.write_text(command + "\n")
    return command


def conditions(cfg, process: Process, noise_std: float) -> dict:
    """The five conditions in the identified range, in deviations; on a process slower
    than ``τ + θ = 20`` samples every episode, hold and step time stretched in proportion."""
    point = make_operating_point(cfg.plant)
    low, high = cfg.setpoint.low - point.y, cfg.setpoint.high - point.y
    _, test = range_protocols(low, high, 1)
    constant = [s for s in test.setpoints if not isinstance(s, list)]
    schedules = [s for s in test.setpoints if isinstance(s, list)]
    needed = (high - low) / abs(process.gain)
    stretch = max(1.0, (process.time_constant + process.dead_time) / 20.0)
    at = lambda samples: round(samples * stretch)  # noqa: E731
    base = replace(test, setpoints=constant, figure_episodes=[], steps=at(200))
    return {
        "constant": replace(base, name="constant"),
        "changes": replace(base, name="changes", setpoints=schedules, hold=at(50)),
        "output_step": replace(
            base,
            name="output_step",
            disturbance_size=0.2 * (high - low),
            disturbance_time=at(100),
        ),
        "load_step": replace(
            base,
            name="load_step",
            input_disturbance_size=0.1 * needed,
            input_disturbance_time=at(60),
        ),
        "noise": replace(base, name="noise", noise_std=noise_std),
    }, (low, high)


def rest_conditions(protocols: dict, process: Process) -> dict:
    """The three noiseless conditions that end at rest, run on for ``20 (τ + θ)`` samples
    (at least 400) after their last change: where the loop comes to rest, the offset."""
    settle = max(400, round(20 * (process.time_constant + process.dead_time)))
    rest = {}
    for name in ("constant", "output_step", "load_step"):
        protocol = protocols[name]
        last = max(
            protocol.disturbance_time if protocol.disturbance_size else 0,
            protocol.input_disturbance_time if protocol.input_disturbance_size else 0,
        )
        rest[name] = replace(protocol, steps=last + settle)
    return rest


def judge(run_dir: Path, process: Process, references: dict) -> dict:
    """The run's controller on the true process beside both PIs of its identified plant
    and the optimum (computed once per process: every seed shares the record)."""
    cfg = load_run_config(run_dir / CONFIG_FILE)
    identified = make_plant(cfg.plant)
    residual = json.loads((run_dir.parents[1] / "model" / "identification.json").read_text())
    protocols, (low, high) = conditions(cfg, process, residual["residual_std"])
    controller = Controller.load(run_dir)
    truth = process.plant()
    key = id(process)
    if key not in references:
        tuning = list(np.linspace(low + 0.1 * (high - low), high - 0.1 * (high - low), 5))
        pi, simc = tune_pi(identified, tuning), simc_pi(identified)
        references[key] = {}
        for name, protocol in protocols.items():
            report, _ = compare(controller, truth, protocol, pi=pi, simc=simc)
            means = {label: c["mean"] for label, c in report["controllers"].items()}
            references[key][name] = {k: v for k, v in means.items() if k != RL}
    rows = {}
    for name, protocol in protocols.items():
        report, _ = compare(controller, truth, protocol, optimum_horizon=None)
        rows[name] = {RL: report["controllers"][RL]["mean"], **references[key][name]}
    offsets = {}
    for name, protocol in rest_conditions(protocols, process).items():
        report, _ = compare(controller, truth, protocol, optimum_horizon=None)
        offsets[name] = report["controllers"][RL]["mean"]["ss_err"]
    return rows, offsets


def offset_table(offsets: dict) -> str:
    """Per process and variant, each seed's largest ``|sp - y|`` at rest (the last 30
    samples of :func:`rest_conditions`' runs) and the condition it is in."""
    lines = ["| process | training | offset at rest, per seed | worst in |", "|---|---|---|---|"]
    for (process, variant), runs in offsets.items():
        worst = [max(run.items(), key=lambda item: item[1]) for run in runs]
        lines.append(
            f"| {process} | {variant} | {', '.join(f'{v:.4f}' for _, v in worst)} | "
            f"{', '.join(name for name, _ in worst)} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/results/processes"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--processes", nargs="+", default=list(PROCESSES), choices=CHOICES)
    parser.add_argument("--variants", nargs="+", default=["printed"], choices=list(VARIANTS))
    parser.add_argument("--noise", type=float, default=0.02, help="record noise / output swing")
    parser.add_argument("--record-seed", type=int, default=0)
    parser.add_argument("--parallel", type=int, default=2, help="trainings at a time")
    parser.add_argument("--train-only", action="store_true")
    parser.add_argument("--markdown", type=Path)
    args = parser.parse_args()
    out = args.out.resolve()
    jobs = {}
    for name in args.processes:
        command = identify(name, out / name, args.noise, args.record_seed)
        window = math.ceil(CHOICES[name].dead_time) + 1  # the inputs in flight, and one
        for variant in args.variants:
            values = scaled(out / name)
            overrides = [o.format(window=window, **values) for o in VARIANTS[variant]]
            for seed in args.seeds:
                run_dir = out / name / variant / str(seed)
                jobs[(name, variant, seed)] = (command, run_dir, [*overrides, f"seed={seed}"])
    runs = train_all(jobs, args.parallel)
    if args.train_only:
        return
    results: dict = {}
    offsets: dict = {}
    references: dict = {}
    for (name, variant, _seed), run_dir in runs.items():
        rows, rest = judge(run_dir, CHOICES[name], references)
        results.setdefault((name, variant), []).append(rows)
        offsets.setdefault((name, variant), []).append(rest)
    text = table(results) + "\n\n" + offset_table(offsets)
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
        raw = {
            f"{p}/{v}": {"conditions": rows, "offsets": offsets[(p, v)]}
            for (p, v), rows in results.items()
        }
        args.markdown.with_suffix(".json").write_text(json.dumps(raw, indent=2))


if __name__ == "__main__":
    main()
