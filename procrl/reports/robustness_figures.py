"""The tracking figure of ``python -m procrl.robustness_report``: each group's lowest-seed
controller and the PI tuned on its nominal plant, on a drifted plant and under the grid's
output step (``robustness_tracking.png``)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from procrl.baselines.pi import PIController, run_pi
from procrl.baselines.reference import PI, RL
from procrl.config import load_run_config
from procrl.files import BEST_FILE, CONFIG_FILE, HYDRA_DIR, ROBUSTNESS_STEM
from procrl.plant.build import make_operating_point, make_plant
from procrl.plant.protocol import TEST, Protocol, tuning_setpoints
from procrl.plant.spec import PlantSpec
from procrl.plotting import ZOOM
from procrl.reports.comparison import compare
from procrl.reports.report import Run
from procrl.reports.robustness import RobustnessGrid, cell_name, in_z
from procrl.reports.robustness_runs import Group
from procrl.rl.controller import Controller

FIGURE_FILE = f"{ROBUSTNESS_STEM}_tracking.png"
FIGURE_CELL = (1.25, 1.0, 0)  # gain factor, time-constant factor, dead time [samples] drawn
FIGURE_SETPOINT = 3.0  # [y unit]

# A group drawn in the figure: its colour index, the group, its controller, its training
# plant and the set-points its PI is tuned on.
Loaded = tuple[int, Group, Controller, PlantSpec, tuple[float, ...]]


def _training(run: Run) -> tuple[PlantSpec, tuple[float, ...]]:
    """The run's training plant and the set-points its PI is tuned on (its config.yaml)."""
    path = run.directory / CONFIG_FILE
    try:
        config = load_run_config(path)
        low_high = config.get("setpoint") or {}
        low, high = low_high.get("low"), low_high.get("high")
        point = make_operating_point(config.plant)
        if point is not None and low is not None and high is not None:  # to deviations
            low, high = low - point.y, high - point.y
        return make_plant(config.plant), tuning_setpoints(low, high)
    except (OmegaConfBaseException, ValueError, TypeError, AttributeError) as error:
        raise ValueError(
            f"{path} holds no training plant ({type(error).__name__}: {error}): give the "
            "config.yaml that procrl.train wrote"
        ) from None


def _controller_file(run: Run, evaluation: Path) -> Path:
    """The controller file that the evaluation scored (``controller=`` of procrl.evaluate,
    in hydra's record of the command; in ``config.yaml`` beside it for folders that
    procrl 0.6 wrote)."""
    config = evaluation.parent / HYDRA_DIR / CONFIG_FILE
    if not config.is_file():
        config = evaluation.parent / CONFIG_FILE
    try:
        name = OmegaConf.load(config).get("controller") if config.is_file() else None
    except OmegaConfBaseException:
        name = None
    return run.directory / str(name or BEST_FILE)


def _output_step(grid: RobustnessGrid) -> Protocol:
    """The grid's output-step protocol (the default step when the grid ran none)."""
    if not grid.output_step:
        grid = replace(grid, output_step=RobustnessGrid().output_step)
    return next(p for p in grid.steps() if p.name.startswith("output step"))


def _evaluated_on_training_plant(result: dict, plant: PlantSpec) -> bool:
    """Whether the evaluation's nominal plant (its step rows, or the unchanged cell) is
    ``plant``; True when the result holds no such row."""
    nominal = [
        row["plant"]
        for row in result["cells"]
        if "gain" not in row or (row["gain"], row["time_constant"], row["delay"]) == (1, 1, 0)
    ]
    if not nominal:
        return True
    expected = in_z(plant)
    return all(
        len(got) == len(want) and np.allclose(got, want, rtol=0.0, atol=1e-9)
        for row in nominal
        for got, want in zip((row["num"], row["den"]), expected, strict=True)
    )


def _draw(
    axes,
    rollout,
    *,
    dt: float,
    start: int,
    colour: str = "0.4",
    style: str = "-",
    label: str = "",
    setpoint_only: bool = False,
) -> None:
    """Episode 0 of ``rollout`` from sample ``start`` on: y on ``axes[0]`` and u on
    ``axes[1]``, or only its set-point on ``axes[0]``."""
    y = [0.0, *rollout["next", "y_true"][0, :, 0].tolist()]  # at rest at t = 0
    time_axis = [dt * t for t in range(len(y))]
    if setpoint_only:
        target = rollout["setpoint"][0, :, 0].tolist()
        axes[0].step(
            time_axis[start:-1],
            target[start:],
            where="post",
            color=colour,
            lw=0.8,
            label="set-point",
        )
        return
    u = rollout["next", "u_last"][0, :, 0].tolist()
    axes[0].plot(time_axis[start:], y[start:], style, color=colour, label=label)
    axes[1].step(time_axis[start:-1], u[start:], style, where="post", color=colour)


def _load(groups: list[Group]) -> tuple[list[Loaded], list[str]]:
    """Each group's lowest-seed controller with its training plant, and a line per group
    that cannot be drawn or was evaluated on another plant than its training plant."""
    notes, loaded = [], []
    for k, group in enumerate(groups):
        run, evaluation = group.runs[0], group.evaluations[0]
        if any("drift" in row for row in group.results[0]["cells"]):
            notes.append(
                f"not drawn in {FIGURE_FILE}: {group.label} drifts a plant of several loops "
                "or an ODE plant; its drift map is each evaluation's robustness.png"
            )
            continue
        try:
            controller = Controller.load(_controller_file(run, evaluation))
            plant, setpoints = _training(run)
        except (FileNotFoundError, ValueError) as error:
            notes.append(f"not drawn in {FIGURE_FILE}: {group.label}: {error}")
            continue
        if not _evaluated_on_training_plant(group.results[0], plant):
            notes.append(
                f"{group.label} (seed {run.seed}) was evaluated on another plant than its "
                f"training plant (plant overrides of procrl.evaluate); {FIGURE_FILE} drifts "
                "the training plant."
            )
        loaded.append((k, group, controller, plant, setpoints))
    return loaded, notes


def _plant_key(plant: PlantSpec, setpoints: tuple[float, ...]) -> str:
    return f"{plant!r} {setpoints}"


def _tune(loaded: list[Loaded], notes: list[str]) -> dict[str, PIController | None]:
    """One PI per distinct nominal plant and its set-points (None where it cannot be
    tuned, with a line in ``notes``)."""
    tuned: dict[str, PIController | None] = {}
    for _, group, _, plant, setpoints in loaded:
        key = _plant_key(plant, setpoints)
        if key not in tuned:
            try:
                tuned[key] = run_pi(group.runs[0].directory, plant, setpoints)
            except ValueError as error:
                notes.append(f"no PI in {FIGURE_FILE} for {group.label}: {error}")
                tuned[key] = None
    return tuned


def _label(figure: Figure, axes, grid: RobustnessGrid, step: Protocol, dt: float) -> None:
    """The titles, axis labels, zoom, grid lines and legend of the figure."""
    axes[0, 0].set(
        ylabel="output y", title=f"{cell_name(*FIGURE_CELL)}, set-point {FIGURE_SETPOINT:g}"
    )
    axes[0, 1].set(
        title=f"{step.name} at sample {grid.step_time}, set-point {grid.step_setpoint:g}, "
        "nominal plant"
    )
    axes[1, 0].set(ylabel="input u")
    for ax in axes[1]:
        ax.set(xlabel=f"time (sampling period dt = {dt:g})")
    axes[0, 0].set_xlim(0, dt * 2 * ZOOM)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=8)
    figure.suptitle(
        "robustness: each group's lowest-seed controller (solid) and the PI tuned on the "
        "nominal plant (dashed)"
    )


def tracking_figure(groups: list[Group]) -> tuple[Figure | None, list[str]]:
    """y (with its set-point) and u of each group's lowest-seed controller and of the PI
    tuned on its nominal plant, on the plant with gain ×1.25 at set-point 3 (left) and
    under the grid's output step on the nominal plant (right).

    Returns the figure (None when no group could be simulated) and a line per group that
    was not drawn or was evaluated on another plant than its training plant.
    """
    grid = RobustnessGrid(**groups[0].results[0]["grid"])
    gain, time_constant, delay = FIGURE_CELL
    drifted = replace(
        TEST, name=cell_name(*FIGURE_CELL), setpoints=[FIGURE_SETPOINT], figure_episodes=[0]
    )
    step = _output_step(grid)
    starts = (0, max(0, grid.step_time - 20))  # the drift's transient; the step's response
    figure = Figure(figsize=(11, 6.5), layout="constrained")
    axes = figure.subplots(2, 2, sharex="col")
    loaded, notes = _load(groups)
    tuned = _tune(loaded, notes)
    several, drawn_pi, dt = len(groups) > 1, set(), 1.0
    for number, (k, group, controller, plant, setpoints) in enumerate(loaded):
        key = _plant_key(plant, setpoints)
        name = f"{group.key}: {group.label}" if several else group.label
        dt = plant.period
        cases = [plant.perturbed(gain=gain, time_constant=time_constant, delay=delay), plant]
        for column, (protocol, case) in enumerate(zip((drifted, step), cases, strict=True)):
            _, rollouts = compare(controller, case, protocol, pi=tuned[key], optimum_horizon=None)
            line = {"dt": dt, "start": starts[column]}
            label = f"procrl {name}, seed {group.runs[0].seed}"
            _draw(axes[:, column], rollouts[RL], **line, colour=f"C{k}", style="-", label=label)
            if number == 0:
                _draw(axes[:, column], rollouts[RL], **line, setpoint_only=True)
            if PI in rollouts and key not in drawn_pi:
                label = PI if len(tuned) == 1 else f"PI tuned on {group.key}'s nominal plant"
                colour = "k" if len(tuned) == 1 else f"C{k}"
                _draw(axes[:, column], rollouts[PI], **line, colour=colour, style="--", label=label)
        drawn_pi.add(key)
    if not loaded:
        return None, notes
    _label(figure, axes, grid, step, dt)
    return figure, notes
