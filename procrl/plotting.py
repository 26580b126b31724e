"""Figure-1-style plots: output against set-point, and the input, for a few episodes."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from matplotlib.figure import Figure
from tensordict import TensorDictBase

ZOOM = 40  # samples shown for constant set-points


def tracking_figure(
    rollouts: Mapping[str, TensorDictBase],
    episodes: Sequence[int] | None = None,
    *,
    dt: float = 1.0,
    title: str = "",
) -> Figure:
    """Tracking (left) and input (right) of each controller in ``rollouts`` for ``episodes``.

    ``rollouts`` maps a controller's label to its ``[episodes, T]`` evaluation rollout;
    every controller is drawn on the same axes, one colour per episode, one line style
    per controller.
    """
    figure = Figure(figsize=(11, 5), layout="constrained")
    ax_y, ax_u = figure.subplots(1, 2, sharex=True)
    styles = ["-", "--", ":", "-."]
    colours = [f"C{i}" for i in range(10)]
    for k, (label, rollout) in enumerate(rollouts.items()):
        count = rollout.shape[0]
        chosen = range(count) if episodes is None else [i for i in episodes if i < count] or [0]
        steps = rollout.shape[-1]
        time = [dt * t for t in range(steps + 1)]
        for c, i in enumerate(chosen):
            colour, style = colours[c % 10], styles[k % 4]
            y = [0.0, *rollout["next", "y_true"][i, :, 0].tolist()]  # at rest at t = 0
            u = rollout["next", "u_last"][i, :, 0].tolist()
            setpoint = rollout["setpoint"][i, :, 0].tolist()
            name = f"sp={setpoint[0]:g}" if min(setpoint) == max(setpoint) else f"episode {i}"
            ax_y.plot(time, y, style, color=colour, label=f"{label}, {name}")
            ax_u.step(time[:-1], u, style, where="post", color=colour)
            if k == 0:
                ax_y.step(time[:-1], setpoint, where="post", color=colour, lw=0.8, alpha=0.5)
    xlabel = f"time (sampling period dt = {dt:g})"
    ax_y.set(xlabel=xlabel, ylabel="output y", title="tracking (thin lines: set-point)")
    ax_u.set(xlabel=xlabel, ylabel="input u", title="input")
    handles, labels = ax_y.get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8)
    for ax in (ax_y, ax_u):
        ax.grid(alpha=0.3)
    first = next(iter(rollouts.values()))["setpoint"]
    if bool((first == first[:, :1]).all()) and first.shape[1] > ZOOM:
        # constant set-points: everything happens in the transient; show it
        for ax in (ax_y, ax_u):
            ax.set_xlim(0, dt * ZOOM)
        title = f"{title} (first {ZOOM} samples; steady afterwards)".strip()
    if title:
        figure.suptitle(title)
    return figure
