"""How well ``procrl.identify`` recovers processes it cannot represent exactly, whether its
standard errors are calibrated, and how long it takes.

What it measures
    * For each example process of :mod:`procrl.identification.example` (a second-order
      lag with a zero; an FOPDT with a fractional dead time) and each record seed, a
      1 000-sample step test with measurement noise of ``--noise`` of the output's span:
      the identified FOPDT's static gain against the true one (% error) and its
      held-out fit (NRMSE %, the last 30 % of the record).
    * Calibration: ``--records`` noisy records (400 samples, 2 % noise, the whole record
      fitted) of the FOPDT process, whose structure the model has: the share whose
      reported ``gain ± 2σ`` holds the true gain (95 % is ideal; the target 90–99 %).
    * Time: for step tests of ``--sizes`` samples (1 000, 10 000 and 100 000), models
      ``fopdt`` and ``auto`` (drift=auto, the default): the fit in process (median of
      3 below 10 000 samples, else one), and the whole command ``python -m
      procrl.identify`` as a user runs it (imports, reading, fit, files, figure).

How to run
    ``python benchmarks/identification.py`` (one or two minutes on 2 cores);
    ``--seeds 0 1 2``, ``--noise 0.01``, ``--records 50``, ``--sizes 1000 10000``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from procrl.identification.example import (
    TRUE_PLANTS,
    U_MAX,
    U_MIN,
    step_test,
    true_plant,
    write_csv,
)
from procrl.identification.fit import identify
from procrl.identification.record import Record


def accuracy(seeds: list[int], noise: float) -> list[str]:
    lines = [
        "| process | seed | gain (true) | gain | error [%] | held-out fit [%] | model |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in TRUE_PLANTS:
        plant = true_plant(name)
        for seed in seeds:
            u, y = step_test(plant, noise=noise, seed=seed)
            fit = identify(Record(u=u, y=y, dt=1.0))
            true = plant.steady_state_gain
            error = 100 * (fit.model.gain - true) / true
            lines.append(
                f"| {name} | {seed} | {true:.4f} | {fit.model.gain:.4f} ± "
                f"{fit.std['gain']:.4f} | {error:+.2f} | {fit.fit_validation:.1f} | "
                f"{fit.model.describe()} |"
            )
    return lines


def calibration(records: int) -> str:
    plant = true_plant("fopdt_fractional")
    true = plant.steady_state_gain
    inside = 0
    for seed in range(records):
        u, y = step_test(plant, samples=400, hold=40, noise=0.02, seed=100 + seed)
        fit = identify(Record(u=u, y=y, dt=1.0), validation_fraction=0.0)
        inside += abs(fit.model.gain - true) <= 2 * fit.std["gain"]
    share = 100 * inside / records
    return f"calibration: the true gain inside ±2σ in {inside} of {records} records ({share:.0f} %)"


def timing(sizes: list[int]) -> list[str]:
    lines = [
        "| samples | model | fit in process [s] | python -m procrl.identify [s] |",
        "|---|---|---|---|",
    ]
    for samples in sizes:
        u, y = step_test(true_plant("second_order_zero"), samples=samples, noise=0.02, seed=0)
        record = Record(u=u, y=y, dt=1.0)
        for model in ("fopdt", "auto"):
            seconds = []
            for _ in range(3 if samples < 10_000 else 1):
                start = time.perf_counter()
                identify(record, kind=model)
                seconds.append(time.perf_counter() - start)
            command = _command(u, y, model)
            lines.append(
                f"| {samples:,} | {model} | {statistics.median(seconds):.2f} | {command:.1f} |"
            )
    return lines


def _command(u, y, model: str) -> float:
    """Wall-clock seconds of ``python -m procrl.identify`` on the record, as a user runs it."""
    with tempfile.TemporaryDirectory() as folder:
        data = write_csv(Path(folder) / "step.csv", u, y)
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "procrl.identify",
                f"data={data}",
                f"u_min={U_MIN:g}",
                f"u_max={U_MAX:g}",
                f"model={model}",
                f"out={folder}/out",
            ],
            check=True,
            capture_output=True,
        )
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--noise", type=float, default=0.01, help="noise std / output span")
    parser.add_argument("--records", type=int, default=50)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000])
    args = parser.parse_args()
    print("\n".join(accuracy(args.seeds, args.noise)))
    print(calibration(args.records))
    print("\n".join(timing(args.sizes)))


if __name__ == "__main__":
    main()
