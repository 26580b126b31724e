"""The robustness grid's figures: procrl's return against the nominal-tuned PI's, in
percent, as a red-blue map over the grid's axes (a plant of one loop) or over drifting
channels and parameters (several loops, an ODE)."""

from __future__ import annotations

import math

from matplotlib.colors import CenteredNorm
from matplotlib.figure import Figure


def heat_map(result: dict) -> Figure:
    """procrl's return against the nominal-tuned PI's, in percent, over gain × time
    constant, one panel per dead-time change (blue: better than the PI)."""
    grid = result["grid"]
    delays, gains, factors = grid["delays"], grid["gains"], grid["time_constants"]
    figure = Figure(figsize=(4.2 * len(delays), 3.8), layout="constrained")
    axes = figure.subplots(1, len(delays), squeeze=False)[0]
    by_cell = {
        (r["gain"], r["time_constant"], r["delay"]): r for r in result["cells"] if "gain" in r
    }
    panels = {
        delay: [[_gap(by_cell.get((g, f, delay))) for f in factors] for g in reversed(gains)]
        for delay in delays
    }
    # one scale for every panel, symmetric about 0 and as wide as the largest gap (in
    # steps of 5 %), so that the ±2 % cells are not all white
    largest = max(
        (abs(v) for rows in panels.values() for r in rows for v in r if v == v), default=0
    )
    norm = _norm(largest)
    image = None
    for ax, delay in zip(axes, delays, strict=True):
        values = panels[delay]
        image = _annotated(ax, values, norm)
        ax.set_xticks(range(len(factors)), [f"×{f:g}" for f in factors])
        ax.set_yticks(range(len(gains)), [f"×{g:g}" for g in reversed(gains)])
        ax.set(xlabel="time constant", ylabel="static gain", title=f"dead time {delay:+d}")
    if image is not None:
        figure.colorbar(image, ax=list(axes), label="procrl vs nominal PI [% of PI return]")
    figure.suptitle("return against the PI tuned on the nominal plant (+: worse)")
    return figure


def drift_map(result: dict) -> Figure:
    """procrl's return against the nominal-tuned PI's, in percent, one row per drifting
    channel (or ODE parameter) and one column per drift (blue: better than the PI)."""
    drifted = [r for r in result["cells"] if "drift" in r]
    subjects = list(dict.fromkeys(r["subject"] for r in drifted))
    drifts = list(dict.fromkeys(r["drift"] for r in drifted))
    by_cell = {(r["subject"], r["drift"]): r for r in drifted}
    values = [[_gap(by_cell.get((s, d))) for d in drifts] for s in subjects]
    largest = max((abs(v) for row in values for v in row if v == v), default=0)
    figure = Figure(
        figsize=(1.3 * len(drifts) + 2.5, 0.55 * len(subjects) + 1.8), layout="constrained"
    )
    ax = figure.subplots()
    image = _annotated(ax, values, _norm(largest))
    ax.set_xticks(range(len(drifts)), drifts, rotation=30, ha="right")
    ax.set_yticks(range(len(subjects)), subjects)
    ax.set(ylabel="channel (output ← input)" if "channel" in drifted[0] else "parameter")
    figure.colorbar(image, ax=ax, label="procrl vs nominal PI [% of PI return]")
    figure.suptitle("return against the PI tuned on the nominal plant (+: worse)")
    return figure


def _norm(largest: float) -> CenteredNorm:
    """One scale symmetric about 0, as wide as the largest gap (in steps of 5 %), so that
    the ±2 % cells are not all white."""
    return CenteredNorm(vcenter=0.0, halfrange=max(5.0, 5.0 * math.ceil(largest / 5.0)))


def _annotated(ax, values: list[list[float]], norm: CenteredNorm):
    """``values`` as a red-blue image with each cell's percentage written in it."""
    image = ax.imshow(values, cmap="RdBu_r", norm=norm, aspect="auto")
    for i, line in enumerate(values):
        for j, value in enumerate(line):
            dark = value == value and abs(value) > 0.6 * norm.halfrange
            ax.text(
                j,
                i,
                percent_label(value),
                ha="center",
                va="center",
                fontsize=9,
                color="white" if dark else "black",
            )  # legible on dark cells
    return image


def percent_label(value: float) -> str:
    """A cell's gap as printed: one decimal below 10 %, whole percent above, never "-0"."""
    if value != value:
        return "n/a"
    text = f"{value:+.1f}" if abs(value) < 9.95 else f"{value:+.0f}"
    return "0" if float(text) == 0 else text


def _gap(row: dict | None) -> float:
    if row is None or row["gap_to_pi_pct"] is None:
        return float("nan")
    return float(row["gap_to_pi_pct"])
