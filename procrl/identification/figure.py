"""The identification figure: the record's output against the model's, the input, and the
residuals with their autocorrelation, the held-out part shaded, the gaps between
segments marked and a fitted drift drawn."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from procrl.identification.fit import Identification
from procrl.identification.record import Record
from procrl.identification.residuals import BAND_Z, autocorrelation

LAGS = 40  # residual autocorrelation shown up to this lag [samples]
POINTS = 4000  # samples drawn per line at most: a longer record is drawn at a stride


def fit_figure(record: Record, fit: Identification) -> Figure:
    """Output and model (top), input (middle), residuals in time and their
    autocorrelation with its 99 % band for white noise (bottom)."""
    time = record.dt * np.arange(record.samples)
    split = record.dt * fit.estimation_samples
    residuals = record.y - fit.simulated
    every = slice(None, None, -(-record.samples // POINTS))
    figure = Figure(figsize=(10, 8), layout="constrained")
    grid = figure.add_gridspec(3, 2, width_ratios=[3, 1])
    output = figure.add_subplot(grid[0, :])
    output.plot(time[every], record.y[every], color="0.55", lw=0.8, label="measured y")
    validation = f", held out: {fit.fit_validation:.1f} %" if fit.fit_validation is not None else ""
    output.plot(
        time[every],
        fit.simulated[every],
        color="C0",
        lw=1.4,
        label=f"model (fit {fit.fit_estimation:.1f} %{validation})",
    )
    if fit.drift.kept:
        trend = fit.y0 + fit.drift.slope * time[[0, -1]]
        output.plot(time[[0, -1]], trend, color="C2", lw=1.0, ls="--", label="drift")
    output.set_ylabel("y")
    output.set_title(fit.model.describe())
    inputs = figure.add_subplot(grid[1, :], sharex=output)
    inputs.step(time[every], record.u[every], where="post", color="C1", lw=1.0)
    inputs.set_ylabel("u")
    error = figure.add_subplot(grid[2, 0], sharex=output)
    error.plot(time[every], residuals[every], color="C3", lw=0.7)
    error.axhline(0.0, color="0.3", lw=0.6)
    error.set_ylabel("y - model")
    error.set_xlabel("time [kept samples]" if len(record.runs) > 1 else "time")
    for axis in (output, inputs, error):
        if fit.fit_validation is not None:
            axis.axvspan(split, time[-1], color="0.92", zorder=0)
        for start, _ in record.runs[1:]:  # a gap: the simulation restarts here
            axis.axvline(time[start], color="0.4", lw=0.6, ls=":")
    output.legend(loc="best", fontsize=8)
    _correlation(figure.add_subplot(grid[2, 1]), residuals, record, fit)
    return figure


def _correlation(axis, residuals: np.ndarray, record: Record, fit: Identification) -> None:
    """The estimation part's residual autocorrelation within its segments, and the band."""
    estimation = fit.estimation_samples
    runs = [(a, min(b, estimation)) for a, b in record.runs if a < estimation]
    lags = min(LAGS, estimation - 1)
    values, _ = autocorrelation(residuals[:estimation], runs, lags)
    axis.bar(np.arange(lags + 1), values, color="C3", width=0.8)
    band = BAND_Z / np.sqrt(estimation)
    axis.axhspan(-band, band, color="C0", alpha=0.15)
    axis.set_xlabel("lag [samples]")
    axis.set_title("residual autocorrelation", fontsize=9)
