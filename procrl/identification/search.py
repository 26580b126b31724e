"""The search for the best model of one kind: the dead time profiled over whole samples
(the candidates screened by a first-order ARX fit), each candidate fitted by output
error (``scipy.optimize.least_squares``), then the fractional part where it pays.

A candidate's parameters are ``[K, τ…, bias, (slope), (θ)]``: the output is
``bias + slope · k + G u`` over the segments (:mod:`procrl.identification.segments`),
``k`` the sample's index among the record's kept samples (a gap's length is not in the
record, so a trend runs over the kept samples only).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from tqdm import tqdm

from procrl.identification.models import LagModel
from procrl.identification.record import DataError, Record
from procrl.identification.segments import Segments

# A fractional dead time is kept only where it lowers Akaike's criterion by this much
# over the best whole number of samples (one parameter more: AIC's own 2, and a margin)
FRACTION_AIC_GAIN = 4.0
PROGRESS_SAMPLES = 10_000  # longer records announce their search and show its progress
# seconds per candidate fit per sample on a 2-core machine (benchmarks/identification.py)
SECONDS_PER_SAMPLE = {"fopdt": 1.5e-6, "sopdt": 1.5e-6}
NUMERIC_ERRORS = (ValueError, ArithmeticError, np.linalg.LinAlgError)


@dataclass(frozen=True)
class Candidate:
    """One output-error fit: its model, bias and trend (``slope`` per sample, 0 without
    ``drift``), its squared error and Akaike's criterion."""

    model: LagModel
    bias: float
    slope: float
    drift: bool
    sse: float
    aic: float
    fractional: bool


class Search:
    """Fits of the estimation part ``data`` of ``record``, each counted on ``bar``."""

    def __init__(self, data: Segments, record: Record, bar: tqdm | None = None) -> None:
        self.data, self.record, self.bar = data, record, bar
        self.time = np.arange(data.samples, dtype=float)

    def profile(
        self, kind: str, delays, *, drift: bool, start: Candidate | None = None
    ) -> Candidate:
        """The best fit over the whole dead times ``delays``, then its fractional part
        where it pays (:data:`FRACTION_AIC_GAIN`).

        The screen's candidates are fitted, then their neighbours beside the best in
        turn while one does better: the screen's ARX fit is biased by output noise
        (slow poles read fast, dead times long), the output-error fit is not.
        """
        tried = {
            n: self.fit(kind, n, fractional=False, drift=drift, start=start)
            for n in self.screen(delays, drift)
        }
        whole = None
        while True:
            fits = [f for f in tried.values() if f is not None]
            if not fits:
                raise DataError(f"data={self.record.source}: no {kind} model fits the record")
            best = min(fits, key=lambda f: f.aic)
            if best is whole:
                break
            whole, n = best, best.model.delay_samples
            for m in (n - 1, n + 1):
                if m in delays and m not in tried:
                    tried[m] = self.fit(kind, m, fractional=False, drift=drift, start=start)
        n = whole.model.delay_samples
        # the fraction of θ in [n - 1, n + 1): either side of the best whole number
        candidates = [
            self.fit(kind, m, fractional=True, drift=drift, start=whole) for m in (n - 1, n)
        ]
        candidates = [f for f in candidates if f is not None]
        fractional = min(candidates, key=lambda f: f.aic) if candidates else None
        if fractional is not None and fractional.aic < whole.aic - FRACTION_AIC_GAIN:
            return fractional
        return whole

    def screen(self, delays, drift: bool, keep: int = 4) -> list[int]:
        """The whole dead times worth an output-error fit: the ``keep`` best by the
        simulated error of a first-order model from an instrumental-variable ARX fit
        (linear least squares and one simulation, milliseconds each) and their
        neighbours; every one of ``delays`` when there are few."""
        if len(delays) <= 3 * keep:
            return list(delays)
        errors = [self.screen_error(n, drift) for n in delays]
        best = [delays[i] for i in np.argsort(errors)[:keep]]
        return sorted({m for n in best for m in (n - 1, n, n + 1) if m in delays})

    def screen_error(self, n: int, drift: bool) -> float:
        """The squared output error of ``y[k] = a y[k-1] + b u[k-n-1] + c (+ d k)`` fitted
        with ``u[k-n-2]`` for ``y[k-1]`` as its instrument: unlike the least-squares
        ARX fit, not biased by output noise towards a fast pole and a long dead time."""
        previous, past, y, k = self.data.lagged(n)
        _, earlier, _, _ = self.data.lagged(n + 1)
        extra = [np.ones(y.size)] + ([k] if drift else [])
        regressors = np.column_stack([previous, past, *extra])
        instruments = np.column_stack([earlier, past, *extra])
        try:
            a, b, c, *d = np.linalg.solve(instruments.T @ regressors, instruments.T @ y)
        except np.linalg.LinAlgError:
            return math.inf
        pole = float(np.clip(a, 0.05, 0.995))
        model = LagModel(
            gain=float(b) / (1.0 - pole),
            time_constants=(-self.record.dt / math.log(pole),),
            dead_time=n * self.record.dt,
            dt=self.record.dt,
        )
        target = self.data.y - c / (1.0 - pole) - (d[0] / (1.0 - pole) * self.time if d else 0.0)
        error = target - self.data.response(model, target)
        sse = float(np.sum(error * error))
        return sse if math.isfinite(sse) else math.inf

    def fit(self, kind: str, n: int, *, fractional: bool, drift: bool, start) -> Candidate | None:
        """Least squares of the output error with the dead time in ``[n, n + 1]`` periods
        (``fractional``) or fixed at ``n``; None when the record cannot hold that dead
        time or the fit fails numerically."""
        if self.bar is not None:
            self.bar.update()
        dt, data = self.record.dt, self.data
        if n < 0 or n >= data.samples - 10:
            return None
        gain0, taus0, bias0, slope0 = self.start(n, kind, drift, start)
        order = len(taus0)
        theta0 = (n + 0.5) * dt if fractional else n * dt
        x0 = [gain0, *taus0, bias0] + ([slope0] if drift else []) + ([theta0] if fractional else [])
        spread = max(abs(gain0) * 1e3, 1e-6)
        free = [-np.inf] * (1 + drift)
        lower = [-spread, *[1e-3 * dt] * order, *free] + ([n * dt] if fractional else [])
        upper = [spread, *[np.inf] * order, *np.negative(free)] + (
            [(n + 1) * dt] if fractional else []
        )
        x0 = np.clip(x0, np.add(lower, 1e-12), np.subtract(upper, 1e-12))

        def model_of(x: np.ndarray) -> LagModel:
            taus = tuple(float(tau) for tau in sorted(x[1 : 1 + order], reverse=True))
            theta = float(x[-1]) if fractional else n * dt
            return LagModel(gain=float(x[0]), time_constants=taus, dead_time=theta, dt=dt)

        def residual(x: np.ndarray) -> np.ndarray:
            target = data.y - x[1 + order]
            if drift:
                target = target - x[2 + order] * self.time
            return target - data.response(model_of(x), target)

        try:
            solution = least_squares(residual, x0, bounds=(lower, upper), x_scale="jac")
        except NUMERIC_ERRORS:
            return None
        sse = float(np.sum(solution.fun**2))
        if not (math.isfinite(sse) and np.all(np.isfinite(solution.x))):
            return None
        parameters = len(x0) + data.levels
        aic = data.samples * math.log(max(sse / data.samples, 1e-300)) + 2 * parameters
        return Candidate(
            model=model_of(solution.x),
            bias=float(solution.x[1 + order]),
            slope=float(solution.x[2 + order]) if drift else 0.0,
            drift=drift,
            sse=sse,
            aic=aic,
            fractional=fractional,
        )

    def start(self, n: int, kind: str, drift: bool, start: Candidate | None):
        """A start for the fit: the previous fit's model, else a first-order ARX fit with
        dead time ``n`` (linear least squares)."""
        if start is not None:
            taus = start.model.time_constants
            if kind == "sopdt" and len(taus) == 1:
                taus = (0.7 * taus[0], 0.3 * taus[0])
            return start.model.gain, taus, start.bias, start.slope
        bias, dt = self.record.y0, self.record.dt
        previous, past, y, k = self.data.lagged(n)  # past: u_{k-n-1}
        columns = [previous - bias, past] + ([k] if drift else [])
        coefficients, *_ = np.linalg.lstsq(np.column_stack(columns), y - bias, rcond=None)
        pole = float(np.clip(coefficients[0], 0.05, 0.995))
        gain = float(coefficients[1]) / (1.0 - pole)
        if not math.isfinite(gain) or gain == 0.0:
            sign = 1.0 if np.cov(self.data.u, self.data.y)[0, 1] >= 0 else -1.0
            gain = sign * float(np.ptp(self.data.y) / max(np.ptp(self.data.u), 1e-12))
        slope = float(coefficients[2]) / (1.0 - pole) if drift else 0.0
        tau = -dt / math.log(pole)
        return gain, ((tau,) if kind == "fopdt" else (0.7 * tau, 0.3 * tau)), bias, slope


def progress_bar(
    record: Record, fits: dict[str, int], announce: Callable[[str], None] | None
) -> tqdm | None:
    """For a record over :data:`PROGRESS_SAMPLES`: ``announce`` the search (samples,
    candidate fits, an estimate of its time) and a bar on stderr through it (on a
    terminal only); None otherwise."""
    if announce is None or record.samples <= PROGRESS_SAMPLES:
        return None
    total = sum(fits.values())
    seconds = sum(count * SECONDS_PER_SAMPLE[kind] for kind, count in fits.items())
    announce(
        f"{record.samples:,} samples, about {total} candidate fits, about "
        f"{seconds * record.samples:.0f} s"
    )
    return tqdm(total=total, file=sys.stderr, disable=None, unit="fit", leave=False)
