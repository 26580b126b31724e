"""The identification figure: the record's output against the model's, the input, and the
residuals with their autocorrelation, the held-out part marked."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from procrl.identification.fit import Identification
from procrl.identification.record import Record

LAGS = 40  # residual autocorrelation shown up to this lag [samples]


def fit_figure(record: Record, fit: Identification) -> Figure:
    """Output and model (top), input (middle), residuals in time and their
    autocorrelation with its 99 % band for white noise (bottom)."""
    time = record.dt * np.arange(record.samples)
    split = record.dt * fit.estimation_samples
    residuals = record.y - fit.simulated
    figure = Figure(figsize=(10, 8), layout="constrained")
    grid = figure.add_gridspec(3, 2, width_ratios=[3, 1])
    output = figure.add_subplot(grid[0, :])
    output.plot(time, record.y, color="0.55", lw=0.8, label="measured y")
    validation = f", held out: {fit.fit_validation:.1f} %" if fit.fit_validation is not None else ""
    output.plot(
        time,
        fit.simulated,
        color="C0",
        lw=1.4,
        label=f"model (fit {fit.fit_estimation:.1f} %{validation})",
    )
    output.set_ylabel("y")
    output.set_title(fit.model.describe())
    inputs = figure.add_subplot(grid[1, :], sharex=output)
    inputs.step(time, record.u, where="post", color="C1", lw=1.0)
    inputs.set_ylabel("u")
    error = figure.add_subplot(grid[2, 0], sharex=output)
    error.plot(time, residuals, color="C3", lw=0.7)
    error.axhline(0.0, color="0.3", lw=0.6)
    error.set_ylabel("y - model")
    error.set_xlabel("time")
    for axis in (output, inputs, error):
        if fit.fit_validation is not None:
            axis.axvspan(split, time[-1], color="0.92", zorder=0)
    output.legend(loc="best", fontsize=8)
    correlation = figure.add_subplot(grid[2, 1])
    centred = residuals[: fit.estimation_samples] - residuals[: fit.estimation_samples].mean()
    lags = np.arange(min(LAGS, centred.size - 1) + 1)
    power = float(centred @ centred) or 1.0
    values = [float(centred[: centred.size - k] @ centred[k:]) / power for k in lags]
    correlation.bar(lags, values, color="C3", width=0.8)
    band = 2.58 / np.sqrt(centred.size)
    correlation.axhspan(-band, band, color="C0", alpha=0.15)
    correlation.set_xlabel("lag [samples]")
    correlation.set_title("residual autocorrelation", fontsize=9)
    return figure
