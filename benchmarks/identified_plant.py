"""From a true process's noisy step test to a controller, judged on the true process.

What it measures
    For each example process of :mod:`procrl.identification.example` (a second-order lag
    with a zero, an FOPDT with a fractional dead time): a step test with noise of
    ``--noise`` of the output's span, ``procrl.identify`` on it, then for each seed two
    trainings by the command identify prints (``printed``: over the identified
    uncertainty family, ``plant.randomize`` from plant.yaml, trained on the unfiltered
    mismatch and shipped with it filtered, ``structure.mismatch_filter=1
    structure.training_mismatch_filter=0``) and variants of it, unfiltered unless
    named: over the family (``family``), on the identified nominal alone (``nominal``,
    ``plant.randomize.*=null``), filtered in training too (``family_filter1``), over
    the family under measurement noise of the fit's residual std (``family_noise``,
    ``env.noise_std``), with ``experiment=robust``'s asymmetric critic and mismatch
    channel (``robust``). Every shipped
    controller is then run on the **true** process beside the PI tuned on the
    identified model (procrl's tuning), the SIMC PI of the identified FOPDT, and the
    optimum that knows the true process, on:

    * ``constant``: the public test's constant set-points, from rest;
    * ``changes``: set-point schedules ([1, 4, 2, 5] and [3, 0.5, 4.5, 2], 50 samples each);
    * ``output_step``: the constant set-points with an unmeasured output step of
      ``--output-step`` at sample 100;
    * ``load_step``: the same with a step of ``--input-step`` on the applied input at 60;
    * ``noise``: the constant set-points with measurement noise of std ``--noise-std``
      (default: the identified model's residual std, the record's own noise).

    Per process, variant and condition: each seed's mean return, the PIs' and the
    optimum's, the gaps of the seeds' mean to both PIs and to the optimum (% of their
    return), how many seeds beat both PIs, and the worst steady-state error (the mean
    ``|sp - y|`` over an episode's last 30 samples; in ``changes`` that is the 20th to
    50th sample after the last change).

How to run
    ``python benchmarks/identified_plant.py --out outputs/results/identified --seeds 0 1 2``
    trains what its folder lacks (two trainings at a time; 4–8 min each on a 2-core
    CPU), then judges; ``--markdown FILE`` writes the table there too.
    ``--model {fopdt,sopdt,auto}`` is the model ``procrl.identify`` fits (default: its
    own, ``auto``; a fresh ``--out`` per model: an identified folder is reused as it is).
    ``--mismatch-filter T`` judges every controller inside its internal model with the
    mismatch filter ``T`` instead of the one it was trained with, as ``procrl.evaluate
    structure=internal_model structure.mismatch_filter=T`` does.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from procrl.baselines.pi import run_pi
from procrl.baselines.reference import OPTIMUM, PI, RL
from procrl.baselines.simc import SIMC, simc_pi
from procrl.config import load_run_config
from procrl.files import CONFIG_FILE, METRICS_FILE
from procrl.identification.example import (
    TRUE_PLANTS,
    U_MAX,
    U_MIN,
    step_test,
    true_plant,
    write_csv,
)
from procrl.plant.build import make_plant
from procrl.plant.family import RANDOMIZED
from procrl.plant.protocol import TEST, TUNING_SETPOINTS
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl.reports.comparison import compare
from procrl.rl.controller import Controller

UNFILTERED = "structure.mismatch_filter=0"
VARIANTS = {  # overrides on the printed command; {noise}: the fit's residual std
    "printed": [],  # over the identified family, trained unfiltered, shipped filtered
    "family": [UNFILTERED],
    "nominal": [UNFILTERED, *(f"plant.randomize.{k}=null" for k in RANDOMIZED)],
    "family_filter1": ["structure.training_mismatch_filter=1"],  # trained filtered too
    "family_noise": [UNFILTERED, "env.noise_std={noise}"],
    # experiment=robust's levers on the printed command: the asymmetric critic and the
    # mismatch channel (its family is the identified one, not the paper plant's)
    "robust": ["network.critic_sees_plant=true", "structure.mismatch_channel=true"],
}
SCHEDULES = [[1.0, 4.0, 2.0, 5.0], [3.0, 0.5, 4.5, 2.0]]


def identify(name: str, folder: Path, noise: float, seed: int, model: str | None = None) -> str:
    """Write the process's step test, identify it (``model=``: fopdt, sopdt or auto;
    None: identify's default); return the printed train command."""
    saved = folder / "train_command.txt"
    if saved.is_file():  # identified already: its runs may be training from it
        return saved.read_text().strip()
    folder.mkdir(parents=True, exist_ok=True)
    u, y = step_test(true_plant(name), noise=noise, seed=seed)
    data = write_csv(folder / "step_test.csv", u, y)
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "procrl.identify",
            f"data={data}",
            f"u_min={U_MIN:g}",
            f"u_max={U_MAX:g}",
            f"out={folder / 'model'}",
            *([f"model={model}"] if model else []),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    print(done.stdout.strip())
    command = done.stdout.strip().splitlines()[-1]
    saved.write_text(command + "\n")
    return command


def train(command: str, run_dir: Path, overrides: list[str]) -> Path:
    if (run_dir / METRICS_FILE).is_file():  # finished (a killed run has a controller.pt)
        return run_dir
    words = [
        *shlex.split(command),
        *overrides,
        f"hydra.run.dir={run_dir}",
        "train.progress=false",
        "train.baselines=false",
    ]
    words[0] = sys.executable
    log = run_dir.parent / f"{run_dir.name}.log"
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as handle:
        subprocess.run(words, stdout=handle, stderr=subprocess.STDOUT, check=True, cwd="/")
    return run_dir


def train_all(jobs: dict, parallel: int) -> dict:
    """Every job ``(command, run_dir, overrides)`` trained, ``parallel`` at a time:
    ``{key: run_dir}``."""
    with ThreadPoolExecutor(parallel) as pool:
        return dict(zip(jobs, pool.map(lambda job: train(*job), jobs.values()), strict=True))


def residual_std(folder: Path) -> float:
    """The identified model's residual std: the record's measurement noise, as the
    engineer knows it from the data."""
    return json.loads((folder / "model" / "identification.json").read_text())["residual_std"]


def conditions(args: argparse.Namespace, noise_std: float) -> dict:
    constant = list(TEST.setpoints)
    return {
        "constant": replace(TEST, name="constant"),
        "changes": replace(TEST, name="changes", setpoints=SCHEDULES, hold=50),
        "output_step": replace(
            TEST,
            name="output_step",
            disturbance_size=args.output_step,
            disturbance_time=100,
            setpoints=constant,
        ),
        "load_step": replace(
            TEST,
            name="load_step",
            input_disturbance_size=args.input_step,
            input_disturbance_time=60,
            setpoints=constant,
        ),
        "noise": replace(TEST, name="noise", noise_std=noise_std, setpoints=constant),
    }


def judge(
    run_dir: Path, truth, protocols: dict, references: dict, mismatch_filter: float | None
) -> dict:
    """The run's controller on the true process; beside it both PIs of its identified
    plant and the true optimum, run once per process (``references`` keeps them: every
    seed of a process identifies the same plant from the same record)."""
    cfg = load_run_config(run_dir / CONFIG_FILE)
    identified = make_plant(cfg.plant)
    controller = Controller.load(run_dir)
    if mismatch_filter is not None:  # in the internal model it was trained in, this filter
        trained = controller.model
        spec = StructureSpec(
            trim_gain=trained.trim_gain,
            trim_band=trained.trim_band,
            mismatch_filter=mismatch_filter,
            predict=trained.predict,
        )
        controller.model = make_internal_model(identified, spec)
    true = replace_limits(truth, identified)
    key = (tuple(identified.num), tuple(identified.den), identified.delay)
    first = key not in references
    if first:
        references[key] = {}
    pi, simc = run_pi(run_dir, identified, TUNING_SETPOINTS), simc_pi(identified)
    rows = {}
    for name, protocol in protocols.items():
        if first:
            report, _ = compare(controller, true, protocol, pi=pi, simc=simc)
            means = {label: c["mean"] for label, c in report["controllers"].items()}
            references[key][name] = {k: v for k, v in means.items() if k != RL}
        else:
            report, _ = compare(controller, true, protocol, optimum_horizon=None)
            means = {RL: report["controllers"][RL]["mean"], **references[key][name]}
        rows[name] = means
    return rows


def replace_limits(truth, identified):
    """The true process with the actuator limits in the identified plant's deviations."""
    return type(truth)(
        num=list(truth.num),
        den=list(truth.den),
        dt=truth.dt,
        sample_time=truth.sample_time,
        delay=truth.delay,
        u_min=identified.u_min,
        u_max=identified.u_max,
    )


def table(results: dict) -> str:
    lines = [
        "| process | training | condition | procrl return (seeds) | PI (tuned) | PI (SIMC) | "
        "optimum | vs PI [%] | vs SIMC [%] | vs optimum [%] | seeds ahead of both PIs | ss max |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (process, variant), runs in results.items():
        for condition in runs[0]:
            returns = [r[condition][RL]["return"] for r in runs]
            first = runs[0][condition]
            pi, simc, best = (first[k]["return"] for k in (PI, SIMC, OPTIMUM))
            mean = float(np.mean(returns))
            gaps = [100 * (ref - mean) / abs(ref) for ref in (pi, simc, best)]
            worst = max(r[condition][RL]["ss_err"] for r in runs)
            ahead = sum(r > max(pi, simc) for r in returns)
            lines.append(
                f"| {process} | {variant} | {condition} | "
                f"{', '.join(f'{v:.1f}' for v in returns)} | {pi:.1f} | {simc:.1f} | {best:.1f} | "
                + " | ".join(f"{g:+.1f}" for g in gaps)
                + f" | {ahead} of {len(returns)} | {worst:.3f} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/results/identified"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--plants", nargs="+", default=list(TRUE_PLANTS), choices=TRUE_PLANTS)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--noise", type=float, default=0.02, help="record noise / output span")
    parser.add_argument("--record-seed", type=int, default=0)
    parser.add_argument(
        "--model",
        default=None,
        choices=["fopdt", "sopdt", "auto"],
        help="the model procrl.identify fits (its model=; default: identify's, auto)",
    )
    parser.add_argument("--output-step", type=float, default=1.0)
    parser.add_argument("--input-step", type=float, default=2.0)
    parser.add_argument("--noise-std", type=float, help="default: the fit's residual std")
    parser.add_argument("--parallel", type=int, default=2, help="trainings at a time")
    parser.add_argument("--train-only", action="store_true")
    parser.add_argument("--markdown", type=Path)
    parser.add_argument(
        "--mismatch-filter", type=float, help="judge every controller with this filter [samples]"
    )
    args = parser.parse_args()
    out = args.out.resolve()
    jobs = {}
    for name in args.plants:
        command = identify(name, out / name, args.noise, args.record_seed, args.model)
        for variant in args.variants:
            for seed in args.seeds:
                run_dir = out / name / variant / str(seed)
                jobs[(name, variant, seed)] = (
                    command,
                    run_dir,
                    [
                        *(
                            o.format(noise=f"{residual_std(out / name):.3g}")
                            for o in VARIANTS[variant]
                        ),
                        f"seed={seed}",
                    ],
                )
    runs = train_all(jobs, args.parallel)
    if args.train_only:
        return
    results: dict = {}
    references: dict = {}
    for (name, variant, _seed), run_dir in runs.items():
        noise = args.noise_std if args.noise_std is not None else residual_std(out / name)
        rows = judge(
            run_dir, true_plant(name), conditions(args, noise), references, args.mismatch_filter
        )
        results.setdefault((name, variant), []).append(rows)
    text = table(results)
    print(text)
    raw = {f"{p}/{v}": rows for (p, v), rows in results.items()}
    if args.markdown:  # the table, and every figure beside it as JSON
        args.markdown.write_text(text + "\n")
        args.markdown.with_suffix(".json").write_text(json.dumps(raw, indent=2))


if __name__ == "__main__":
    main()
