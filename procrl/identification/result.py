"""A fit's result: the model with its uncertainty, how well it reproduces the record
(NRMSE on the estimation and held-out parts), its residuals' whiteness and the drift,
as identification.json has them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from procrl.identification.models import LagModel
from procrl.identification.record import DataError, Record
from procrl.identification.residuals import whiteness, whiteness_warning
from procrl.identification.search import Candidate
from procrl.identification.segments import Segments

PARAMETERS = {
    "fopdt": ("gain", "time_constant", "dead_time"),
    "sopdt": ("gain", "time_constant", "time_constant_2", "dead_time"),
}


@dataclass(frozen=True)
class Drift:
    """The output's linear trend: ``mode`` asked for (true, false, auto), whether the
    fit ``kept`` it, its ``slope`` and standard error ``std`` [y unit per time unit]
    (None where none was fitted; with ``kept`` false, the rejected fit's)."""

    mode: str
    kept: bool
    slope: float | None = None
    std: float | None = None

    def as_dict(self) -> dict:
        return {"mode": self.mode, "kept": self.kept, "slope": self.slope, "std": self.std}


@dataclass(frozen=True)
class Identification:
    """A fitted model with its uncertainty and how well it reproduces the record.

    ``std`` holds the standard errors of ``gain``, the time constants, ``dead_time`` and
    the output's operating point ``y0`` (``bias``); ``fit_estimation`` and
    ``fit_validation`` are NRMSE fits [%] (100: exact; MATLAB's ``compare``);
    ``simulated`` is the output fitted, the trend included; ``whiteness`` the check of
    the estimation part's residuals (:func:`procrl.identification.residuals.whiteness`).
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
    drift: Drift = Drift("false", False)
    whiteness: dict = field(default_factory=dict)
    segments: int = 1

    def as_dict(self) -> dict:
        """The fit as identification.json has it: Python's own numbers throughout."""
        model = self.model
        values = {"gain": model.gain, "dead_time": model.dead_time}
        for name, tau in zip(PARAMETERS[model.kind][1:-1], model.time_constants, strict=True):
            values[name] = tau
        return _plain(
            {
                "model": model.kind,
                "description": model.describe(),
                "parameters": values,
                "std": self.std,
                "operating_point_y": self.y0,
                "drift": self.drift.as_dict(),
                "fit_percent": {
                    "estimation": self.fit_estimation,
                    "validation": self.fit_validation,
                },
                "estimation_samples": self.estimation_samples,
                "segments": self.segments,
                "residual_std": self.noise_std,
                "whiteness": self.whiteness
                | {"warning": whiteness_warning(self.whiteness, model.kind, self.drift.kept)},
                "fractional_dead_time": self.fractional,
                "aic": self.aic,
            }
        )


def _plain(value):
    """``value`` with numpy's scalars as Python's (YAML and JSON take only those)."""
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(item) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def nrmse_fit(y: np.ndarray, simulated: np.ndarray) -> float:
    """``100 (1 - ||y - ŷ|| / ||y - mean(y)||)`` [%]: 100 exact, 0 no better than the mean."""
    spread = float(np.linalg.norm(y - y.mean()))
    if spread == 0.0:
        return math.nan
    return 100.0 * (1.0 - float(np.linalg.norm(y - simulated)) / spread)


def judge(best: Candidate, data: Segments, record: Record, estimation: int, mode) -> Identification:
    """The fit's covariance (:func:`_covariance`), its NRMSE on both parts and its
    residuals' whiteness; ``mode`` the drift option it was fitted under."""
    model, trend, head = best.model, best.drift, data.head(estimation)
    x, simulate = _parameters(best, data)
    whole = None if best.fractional else 1 + len(model.time_constants)  # θ's index in x
    covariance, residuals, variance = _covariance(simulate, x, head, whole, record.dt)
    deviations = np.sqrt(np.maximum(np.diag(covariance), 0.0)).tolist()
    if not all(math.isfinite(v) for v in [*deviations, variance, best.aic]):
        raise DataError(
            f"data={record.source}: the {model.kind} fit's covariance is not finite (the "
            "parameters cannot be told apart); move the input further or for longer"
        )
    simulated = simulate(x, data, estimation)
    validation = (
        nrmse_fit(data.y[estimation:], simulated[estimation:])
        if estimation < data.samples
        else None
    )
    if validation is not None and not math.isfinite(validation):
        validation = None
    drift = Drift(
        str(mode).lower(),
        trend,
        best.slope / record.dt if trend else None,
        deviations[-1] / record.dt if trend else None,
    )
    return Identification(
        model=model,
        y0=best.bias,
        std=dict(zip([*PARAMETERS[model.kind], "bias"], deviations, strict=False)),
        covariance=covariance,
        fit_estimation=nrmse_fit(head.y, simulated[:estimation]),
        fit_validation=validation,
        estimation_samples=estimation,
        noise_std=math.sqrt(variance),
        fractional=best.fractional,
        aic=best.aic,
        simulated=simulated,
        drift=drift,
        whiteness=whiteness(residuals, head.runs),
        segments=len(data.runs),
    )


def _parameters(best: Candidate, data: Segments):
    """``(x, simulate)``: the fit's parameters ``[K, τ…, θ, bias, (slope)]`` and the
    output they give over a part of the record (its later segments' levels fitted to
    its samples before ``fitted``)."""
    model, trend = best.model, best.drift
    order = len(model.time_constants)
    x = np.array(
        [model.gain, *model.time_constants, model.dead_time, best.bias]
        + ([best.slope] if trend else [])
    )
    time = np.arange(data.samples, dtype=float)

    def simulate(p: np.ndarray, part: Segments, fitted: int | None = None) -> np.ndarray:
        lag = LagModel(
            gain=float(p[0]),
            time_constants=tuple(float(tau) for tau in p[1 : 1 + order]),
            dead_time=max(float(p[1 + order]), 0.0),
            dt=model.dt,
        )
        level = p[2 + order] + p[3 + order] * time[: part.samples] if trend else p[2 + order]
        return level + part.response(lag, part.y - level, fitted)

    return x, simulate


def _covariance(simulate, x: np.ndarray, head: Segments, whole: int | None, dt: float):
    """``(covariance, residuals, variance)`` over the estimation part ``head``: the
    central-difference Jacobian at the optimum and the residual variance
    ``SSE / (N - p)``, ``p`` the parameters and the later segments' levels; ``whole``
    the index of a dead time fixed at a whole number of samples."""
    steps = np.maximum(np.abs(x) * 1e-5, 1e-7)
    if whole is not None:
        # a whole dead time was chosen: its uncertainty is still the fit's sensitivity to it
        steps[whole] = max(steps[whole], 1e-3 * dt)
    jacobian = np.column_stack(
        [
            (simulate(x + e, head) - simulate(x - e, head)) / (2 * h)
            for e, h in ((np.eye(x.size)[i] * steps[i], steps[i]) for i in range(x.size))
        ]
    )
    residuals = head.y - simulate(x, head)
    dof = max(head.samples - x.size - head.levels, 1)
    variance = float(residuals @ residuals) / dof
    return variance * np.linalg.pinv(jacobian.T @ jacobian), residuals, variance
