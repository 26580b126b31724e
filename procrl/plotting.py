"""Figure-1-style plots: output against set-point, and the input, for a few episodes."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

from matplotlib.figure import Figure
from tensordict import TensorDictBase

if TYPE_CHECKING:  # a sibling of the runtime: its type only
    from procrl_runtime import OperatingPoint

ZOOM = 40  # samples shown for constant set-points


def tracking_figure(
    rollouts: Mapping[str, TensorDictBase],
    episodes: Sequence[int] | None = None,
    *,
    dt: float = 1.0,
    title: str = "",
    y_names: Sequence[str] | None = None,
    u_names: Sequence[str] | None = None,
    operating_point: OperatingPoint | None = None,
) -> Figure:
    """Tracking (left) and input (right) of each controller in ``rollouts`` for ``episodes``.

    ``rollouts`` maps a controller's label to its ``[episodes, T]`` evaluation rollout;
    every controller is drawn on the same axes, one colour per episode, one line style
    per controller. A plant with several outputs or inputs gets one axis per output
    (left column) and per input (right column), labelled ``y_names`` and ``u_names``.
    With an ``operating_point`` the rollouts' deviations are drawn in the plant's units,
    the axes labelled with its signals' names and units.
    """
    y0, u0 = (operating_point.y, operating_point.u) if operating_point else (0.0, 0.0)
    first = next(iter(rollouts.values()))
    n_y, n_u = first["setpoint"].shape[-1], first["next", "u_last"].shape[-1]
    rows = max(n_y, n_u)
    figure = Figure(figsize=(11, 5 if rows == 1 else 2.6 * rows + 1), layout="constrained")
    axes = figure.subplots(rows, 2, sharex=True, squeeze=False)
    styles = ["-", "--", ":", "-."]
    colours = [f"C{i}" for i in range(10)]
    for k, (label, rollout) in enumerate(rollouts.items()):
        count = rollout.shape[0]
        chosen = range(count) if episodes is None else [i for i in episodes if i < count] or [0]
        steps = rollout.shape[-1]
        time = [dt * t for t in range(steps + 1)]
        for c, i in enumerate(chosen):
            colour, style = colours[c % 10], styles[k % 4]
            setpoints = rollout["setpoint"][i]
            constant = bool((setpoints == setpoints[:1]).all())
            name = (
                "sp=" + ",".join(f"{v + y0:.4g}" for v in setpoints[0].tolist())
                if constant
                else f"episode {i}"
            )
            for out in range(n_y):
                start = float(rollout["y_true"][i, 0, out])  # the output at t = 0
                y = [y0 + v for v in (start, *rollout["next", "y_true"][i, :, out].tolist())]
                axes[out, 0].plot(time, y, style, color=colour, label=f"{label}, {name}")
                if k == 0:
                    sp = [y0 + v for v in setpoints[:, out].tolist()]
                    axes[out, 0].step(time[:-1], sp, where="post", color=colour, lw=0.8, alpha=0.5)
            for inp in range(n_u):
                u = [u0 + v for v in rollout["next", "u_last"][i, :, inp].tolist()]
                axes[inp, 1].step(time[:-1], u, style, where="post", color=colour)
    time_unit = operating_point.time_unit if operating_point is not None else ""
    unit = f" [{time_unit}]" if time_unit else ""
    xlabel = f"time{unit} (sampling period dt = {dt:g})"
    if operating_point is not None:
        y_names, u_names = [operating_point.label("y")], [operating_point.label("u")]
    for out in range(n_y):
        label = "output y" if y_names is None else f"output {y_names[out]}"
        axes[out, 0].set(ylabel=label)
    for inp in range(n_u):
        label = "input u" if u_names is None else f"input {u_names[inp]}"
        axes[inp, 1].set(ylabel=label)
    for extra in range(n_y, rows):
        axes[extra, 0].set_visible(False)
    for extra in range(n_u, rows):
        axes[extra, 1].set_visible(False)
    axes[0, 0].set(title="tracking (thin lines: set-point)")
    axes[0, 1].set(title="input")
    axes[n_y - 1, 0].set(xlabel=xlabel)
    axes[n_u - 1, 1].set(xlabel=xlabel)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    sp_all = first["setpoint"]
    if bool((sp_all == sp_all[:, :1]).all()) and sp_all.shape[1] > ZOOM:
        # constant set-points: everything happens in the transient; show it
        for ax in axes.flat:
            ax.set_xlim(0, dt * ZOOM)
        title = f"{title} (first {ZOOM} samples; steady afterwards)".strip()
    if title:
        figure.suptitle(title)
    return figure
