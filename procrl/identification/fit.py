"""Output-error identification of a lag with dead time, the workflow of MATLAB's
``procest(data, 'P1D')`` with ``getcov``: the simulated (not one-step-predicted) output
fitted to the record by ``scipy.optimize.least_squares``, the dead time profiled over
whole samples with a fractional part, the parameters' covariance from the Jacobian, and
the fit judged on a held-out part of the record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from procrl.identification.models import KINDS, LagModel
from procrl.identification.record import DataError, Record

# A fractional dead time is kept only where it lowers Akaike's criterion by this much
# over the best whole number of samples (one parameter more: AIC's own 2, and a margin)
FRACTION_AIC_GAIN = 4.0
GAIN_SIGNIFICANCE = 3.0  # |K| must exceed this many standard errors
SETTLING_LIMIT = 4.0  # the slowest time constant may not exceed this share of the record
PARAMETERS = {
    "fopdt": ("gain", "time_constant", "dead_time"),
    "sopdt": ("gain", "time_constant", "time_constant_2", "dead_time"),
}


@dataclass(frozen=True)
class Identification:
    """A fitted model with its uncertainty and how well it reproduces the record.

    ``std`` holds the standard errors of ``gain``, the time constants, ``dead_time`` and
    the output's operating point ``y0`` (``bias``); ``fit_estimation`` and
    ``fit_validation`` are NRMSE fits [%] (100: exact; MATLAB's ``compare``).
    """

    model: LagModel
    y0: float
    std: dict[str, float]
    covariance: np.ndarray
    fit_estimation: float
    fit_validation: float | None
    estimation_samples: int
    noise_std: float
    fractional: bool
    aic: float
    simulated: np.ndarray = field(repr=False)  # the model's output over the whole record

    def as_dict(self) -> dict:
        model = self.model
        values = {"gain": model.gain, "dead_time": model.dead_time}
        for name, tau in zip(PARAMETERS[model.kind][1:-1], model.time_constants, strict=True):
            values[name] = tau
        return {
            "model": model.kind,
            "description": model.describe(),
            "parameters": values,
            "std": self.std,
            "operating_point_y": self.y0,
            "fit_percent": {"estimation": self.fit_estimation, "validation": self.fit_validation},
            "estimation_samples": self.estimation_samples,
            "residual_std": self.noise_std,
            "fractional_dead_time": self.fractional,
            "aic": self.aic,
        }


def nrmse_fit(y: np.ndarray, simulated: np.ndarray) -> float:
    """``100 (1 - ||y - ŷ|| / ||y - mean(y)||)`` [%]: 100 exact, 0 no better than the mean."""
    spread = float(np.linalg.norm(y - y.mean()))
    if spread == 0.0:
        return math.nan
    return 100.0 * (1.0 - float(np.linalg.norm(y - simulated)) / spread)


def identify(
    record: Record,
    *,
    kind: str = "fopdt",
    validation_fraction: float = 0.3,
    max_dead_time: int | None = None,
) -> Identification:
    """Fit a model of ``kind`` to the record's first ``1 - validation_fraction`` and judge
    it on the rest (simulated from the record's start, so the held-out part begins in the
    state the data left it).

    Parameters
    ----------
    kind : {"fopdt", "sopdt", "auto"}
        The model; ``auto``: the one with the better held-out fit (Akaike's criterion on
        the estimation part when nothing is held out).
    validation_fraction : float in [0, 0.5]
        Share of the record's end held out from the fit.
    max_dead_time : int >= 0 or None
        Largest dead time profiled [samples]; None: a fifth of the estimation part, at most 100.
    """
    if kind not in (*KINDS, "auto"):
        raise DataError(f"model={kind} is not a model procrl fits: give fopdt, sopdt or auto")
    if not 0.0 <= validation_fraction <= 0.5:
        raise DataError(f"validation_fraction must lie in [0, 0.5], got {validation_fraction}")
    if kind == "auto":
        fits = [
            identify(
                record, kind=k, validation_fraction=validation_fraction, max_dead_time=max_dead_time
            )
            for k in KINDS
        ]
        if validation_fraction > 0 and all(f.fit_validation is not None for f in fits):
            return max(fits, key=lambda f: f.fit_validation)
        return min(fits, key=lambda f: f.aic)
    estimation = record.samples - round(validation_fraction * record.samples)
    u = record.u - record.u0
    y = record.y
    most = max_dead_time if max_dead_time is not None else min(estimation // 5, 100)
    if isinstance(most, bool) or not isinstance(most, int) or most < 0:
        raise DataError(f"max_dead_time must be a whole number of samples >= 0, got {most!r}")
    fopdt = _profile(u[:estimation], y[:estimation], record, range(most + 1), "fopdt")
    best = fopdt
    if kind == "sopdt":
        whole = fopdt["model"].delay_samples
        best = _profile(
            u[:estimation], y[:estimation], record, range(whole + 2), "sopdt", start=fopdt
        )
    return _judge(best, record, u, y, estimation)


def _profile(u, y, record: Record, delays: range, kind: str, start: dict | None = None) -> dict:
    """The best fit over whole dead times ``delays``, then its fractional part where it
    pays (:data:`FRACTION_AIC_GAIN`)."""
    fits = [
        _fit(u, y, record, kind, n, fractional=False, start=start)
        for n in _screen(u, y, record, delays)
    ]
    fits = [f for f in fits if f is not None]
    if not fits:
        raise DataError(f"data={record.source}: no {kind} model fits the record")
    whole = min(fits, key=lambda f: f["aic"])
    n = whole["model"].delay_samples
    # the fraction of θ in [n - 1, n + 1): either side of the best whole number
    candidates = [
        _fit(u, y, record, kind, m, fractional=True, start=whole) for m in (n - 1, n) if m >= 0
    ]
    candidates = [f for f in candidates if f is not None]
    fractional = min(candidates, key=lambda f: f["aic"]) if candidates else None
    if fractional is not None and fractional["aic"] < whole["aic"] - FRACTION_AIC_GAIN:
        return fractional
    return whole


def _screen(u, y, record: Record, delays: range, keep: int = 4) -> list[int]:
    """The whole dead times worth an output-error fit: the ``keep`` best of a first-order
    ARX fit's one-step error (linear least squares, microseconds each) and their
    neighbours; every one of ``delays`` when there are few."""
    if len(delays) <= 3 * keep:
        return list(delays)
    errors = []
    for n in delays:
        past = np.concatenate([np.zeros(n + 1), u])[: u.size]
        regressors = np.column_stack([y[:-1], past[1:], np.ones(u.size - 1)])
        _, sse, *_ = np.linalg.lstsq(regressors, y[1:], rcond=None)
        errors.append(float(sse[0]) if sse.size else 0.0)
    best = [delays[i] for i in np.argsort(errors)[:keep]]
    return sorted({m for n in best for m in (n - 1, n, n + 1) if m in delays})


def _fit(u, y, record: Record, kind: str, n: int, *, fractional: bool, start: dict | None):
    """Least squares of the output error with the dead time in ``[n, n + 1]`` periods
    (``fractional``) or fixed at ``n``; None when the record cannot hold that dead time."""
    dt = record.dt
    if n >= u.size - 10:
        return None
    gain0, taus0, bias0 = _start(u, y, record, n, kind, start)
    theta0 = (n + 0.5) * dt if fractional else n * dt
    x0 = [gain0, *taus0, bias0] + ([theta0] if fractional else [])
    spread = max(abs(gain0) * 1e3, 1e-6)
    lower = [-spread, *[1e-3 * dt] * len(taus0), -np.inf] + ([n * dt] if fractional else [])
    upper = [spread, *[np.inf] * len(taus0), np.inf] + ([(n + 1) * dt] if fractional else [])
    x0 = np.clip(x0, np.add(lower, 1e-12), np.subtract(upper, 1e-12))

    def model_of(x: np.ndarray) -> LagModel:
        taus = tuple(sorted(x[1 : 1 + len(taus0)], reverse=True))
        theta = x[-1] if fractional else n * dt
        return LagModel(gain=float(x[0]), time_constants=taus, dead_time=float(theta), dt=dt)

    def residual(x: np.ndarray) -> np.ndarray:
        return y - x[1 + len(taus0)] - model_of(x).simulate(u)

    solution = least_squares(residual, x0, bounds=(lower, upper), x_scale="jac", method="trf")
    sse = float(np.sum(solution.fun**2))
    parameters = len(x0)
    aic = u.size * math.log(max(sse / u.size, 1e-300)) + 2 * parameters
    return {
        "model": model_of(solution.x),
        "bias": float(solution.x[1 + len(taus0)]),
        "sse": sse,
        "aic": aic,
        "fractional": fractional,
        "kind": kind,
    }


def _start(u, y, record: Record, n: int, kind: str, start: dict | None):
    """A start for the fit: the previous fit's model, else a first-order ARX fit with dead
    time ``n`` (linear least squares)."""
    if start is not None:
        model = start["model"]
        taus = model.time_constants
        if kind == "sopdt" and len(taus) == 1:
            taus = (0.7 * taus[0], 0.3 * taus[0])
        return model.gain, taus, start["bias"]
    bias = record.y0
    past = np.concatenate([np.zeros(n + 1), u])[: u.size]  # u_{k-n-1}
    regressors = np.column_stack([y[:-1] - bias, past[1:]])
    coefficients, *_ = np.linalg.lstsq(regressors, y[1:] - bias, rcond=None)
    pole = float(np.clip(coefficients[0], 0.05, 0.995))
    gain = float(coefficients[1]) / (1.0 - pole)
    if not math.isfinite(gain) or gain == 0.0:
        gain = float(np.ptp(y) / max(np.ptp(u), 1e-12))
    tau = -record.dt / math.log(pole)
    return gain, ((tau,) if kind == "fopdt" else (0.7 * tau, 0.3 * tau)), bias


def _judge(best: dict, record: Record, u, y, estimation: int) -> Identification:
    """The fit's covariance (central-difference Jacobian at the optimum, residual variance
    ``SSE / (N - p)``), its NRMSE on both parts, refused when unstable or insignificant."""
    model, bias = best["model"], best["bias"]
    names = PARAMETERS[model.kind]
    x = np.array([model.gain, *model.time_constants, model.dead_time, bias])

    def simulate(p: np.ndarray, samples: int) -> np.ndarray:
        taus = tuple(p[1:-2])
        lag = LagModel(gain=p[0], time_constants=taus, dead_time=max(p[-2], 0.0), dt=record.dt)
        return p[-1] + lag.simulate(u[:samples])

    steps = np.maximum(np.abs(x) * 1e-5, 1e-7)
    if not best["fractional"]:
        # a whole dead time was chosen: its uncertainty is still the fit's sensitivity to it
        steps[-2] = max(steps[-2], 1e-3 * record.dt)
    jacobian = np.column_stack(
        [
            (simulate(x + e, estimation) - simulate(x - e, estimation)) / (2 * h)
            for e, h in ((np.eye(x.size)[i] * steps[i], steps[i]) for i in range(x.size))
        ]
    )
    residuals = y[:estimation] - simulate(x, estimation)
    dof = max(estimation - x.size, 1)
    variance = float(residuals @ residuals) / dof
    covariance = variance * np.linalg.pinv(jacobian.T @ jacobian)
    std = dict(
        zip([*names, "bias"], np.sqrt(np.maximum(np.diag(covariance), 0.0)).tolist(), strict=True)
    )
    simulated = simulate(x, record.samples)
    _refuse(model, std, record)
    validation = (
        nrmse_fit(y[estimation:], simulated[estimation:]) if estimation < record.samples else None
    )
    if validation is not None and not math.isfinite(validation):
        validation = None
    return Identification(
        model=model,
        y0=bias,
        std=std,
        covariance=covariance,
        fit_estimation=nrmse_fit(y[:estimation], simulated[:estimation]),
        fit_validation=validation,
        estimation_samples=estimation,
        noise_std=math.sqrt(variance),
        fractional=best["fractional"],
        aic=best["aic"],
        simulated=simulated,
    )


def _refuse(model: LagModel, std: dict[str, float], record: Record) -> None:
    """A model the record does not support: a lag slower than the record can show (the
    process may be integrating or unstable), or a gain within its noise."""
    duration = record.dt * record.samples
    slowest = max(model.time_constants)
    if slowest > SETTLING_LIMIT * duration:
        raise DataError(
            f"data={record.source}: the fitted time constant {slowest:.4g} is over "
            f"{SETTLING_LIMIT:g}× the record's {duration:g} (the response never settles: an "
            "integrating or unstable process, or a record too short); record until the "
            "output settles after each step"
        )
    if not abs(model.gain) > GAIN_SIGNIFICANCE * std["gain"]:
        raise DataError(
            f"data={record.source}: the fitted gain {model.gain:.4g} ± {std['gain']:.3g} is "
            f"not significant (under {GAIN_SIGNIFICANCE:g} standard errors); move the input "
            "further or for longer so the output's response stands out of its noise"
        )
