"""Records of known processes to try identification on, and to check it against:
``python -m procrl.identification.example step_test.csv`` writes a noisy step test.

Both processes lie outside the model ``procrl.identify`` fits by default, as a real one
does: ``second_order_zero`` is two lags and a zero, ``fopdt_fractional`` has a dead time
between samples. Each is a :class:`procrl.plant.spec.PlantSpec`, so the controller
trained on the identified model can be judged on the true process
(``benchmarks/identified_plant.py``).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import control
import numpy as np
from scipy.signal import lfilter

from procrl.identification.models import LagModel
from procrl.plant.spec import PlantSpec

U_MIN, U_MAX = -10.0, 30.0  # the actuator of every example process [u unit]


def true_plant(name: str) -> PlantSpec:
    """An example process, sampled every 1 time unit, in deviations from rest.

    ``second_order_zero``: ``0.4 (2 s + 1) e^{-2 s} / ((8 s + 1)(3 s + 1))``;
    ``fopdt_fractional``: ``0.35 e^{-2.5 s} / (7 s + 1)``.
    """
    if name == "second_order_zero":
        den = np.polymul([8.0, 1.0], [3.0, 1.0])
        return PlantSpec(
            num=[0.8, 0.4],
            den=list(den),
            dt=None,
            sample_time=1.0,
            delay=2,
            u_min=U_MIN,
            u_max=U_MAX,
        )
    if name == "fopdt_fractional":
        num, den, delay = LagModel(
            gain=0.35, time_constants=(7.0,), dead_time=2.5, dt=1.0
        ).discrete()
        return PlantSpec(
            num=list(num[1:]), den=list(den), dt=1.0, delay=delay, u_min=U_MIN, u_max=U_MAX
        )
    raise ValueError(f"no example process {name!r}: give one of {', '.join(TRUE_PLANTS)}")


TRUE_PLANTS = ("second_order_zero", "fopdt_fractional")


def simulate(plant: PlantSpec, u: np.ndarray) -> np.ndarray:
    """``y`` of ``plant`` from rest for the input ``u`` (``y[k]`` before ``u[k]`` acts)."""
    num, den = (np.asarray(c, dtype=float).ravel() for c in control.tfdata(plant.system))
    num = np.concatenate([np.zeros(den.size - num.size), num])  # same degree: z^-k form
    return lfilter(num, den, u)


def step_test(
    plant: PlantSpec,
    *,
    samples: int = 1000,
    hold: int = 50,
    u0: float = 5.0,
    y0: float = 2.0,
    noise: float = 0.02,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """``(u, y)`` of a step test around the operating point ``(u0, y0)``: the input held
    at random levels within the actuator's range for ``hold`` samples each, the output
    measured with Gaussian noise of ``noise`` times its span."""
    rng = np.random.default_rng(seed)
    levels = rng.uniform(0.0, 0.6 * plant.u_max, size=-(-samples // hold))
    u = np.repeat(levels, hold)[:samples]
    u[:hold] = u0  # at rest at the operating point first
    clean = y0 + simulate(plant, u - u0)
    span = float(np.ptp(clean))
    return u, clean + rng.normal(0.0, noise * span, samples)


def write_csv(path: str | Path, u: np.ndarray, y: np.ndarray, dt: float = 1.0) -> Path:
    """The record as ``time,u,y`` rows, as ``procrl.identify`` reads them."""
    path = Path(path)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["time", "u", "y"])
        for k, (u_k, y_k) in enumerate(zip(u, y, strict=True)):
            writer.writerow([f"{k * dt:g}", f"{u_k:.6g}", f"{y_k:.6g}"])
    return path


def main() -> None:
    parser = argparse.ArgumentParser(
        prog="python -m procrl.identification.example",
        description="Write a noisy step test of an example process as a CSV (time,u,y).",
    )
    parser.add_argument("out", help="the CSV to write")
    parser.add_argument("--plant", choices=TRUE_PLANTS, default="second_order_zero")
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--noise", type=float, default=0.02, help="noise std / output span")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    u, y = step_test(true_plant(args.plant), samples=args.samples, noise=args.noise, seed=args.seed)
    print(f"written: {write_csv(args.out, u, y)} ({args.plant}, limits [{U_MIN:g}, {U_MAX:g}])")


if __name__ == "__main__":
    main()
