"""The robustness protocol: a controller on drifted plants and under unmeasured steps.

``python -m procrl.evaluate run=<run dir> protocol=robustness`` scores the run's
controller on a grid of plants around its own (static gain × pole time constant × dead
time), each cell run like the public test, and under an unmeasured output step and an
input step at the nominal plant. Every cell is scored against the PI tuned on the
*nominal* plant (as it would stay in service) and against the optimum recomputed for
that cell's plant (it always knows the plant). The steady-state error shows whether a
controller settles on the set-point.

A plant of several loops drifts one channel at a time (each factor of ``gains``,
``time_constants`` and ``delays`` on its own, channel by channel); an ODE plant drifts
the right-hand side's parameters that ``parameters`` names, one at a time. Their cells
run the run's own test set-points, and the steps are sized in units of each output's
and input's scale (``scaled_output_step``, ``scaled_input_step``).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import control
import numpy as np
from hydra.core.config_store import ConfigStore

from procrl.baselines.pi import PIController
from procrl.baselines.reference import OPTIMUM, PI, RL
from procrl.baselines.simc import SIMC
from procrl.files import ROBUSTNESS_STEM
from procrl.plant.protocol import TEST, Protocol
from procrl.plant.spec import PlantSpec
from procrl.reports.comparison import compare
from procrl.reports.grid_progress import GridProgress, GridRun, controllers, grid_plan
from procrl.reports.robustness_maps import drift_map, heat_map
from procrl.rl.controller import Controller

COLUMNS = ("return", "iae", "tv", "ss_err")


@dataclass
class RobustnessGrid:
    """The drift grid and the step disturbances (``protocol=robustness`` in
    ``procrl.evaluate``; every field is an override, e.g. ``protocol.gains=[0.8,1.2]``).

    Parameters
    ----------
    gains : list of float > 0
        Factors on the plant's static gain.
    time_constants : list of float > 0
        Factors on every pole's time constant, at the same static gain
        (:meth:`procrl.plant.spec.PlantSpec.perturbed`).
    delays : list of int
        Samples of dead time added (negative: removed).
    output_step, input_step : float
        Sizes of the unmeasured steps on the output [y unit] and on the applied input
        [u unit] (0: not run), from sample ``step_time`` on, at set-point
        ``step_setpoint``, on the nominal plant.
    parameters : dict of str to list of float > 0
        An ODE plant's drift: factors on the named parameters of its right-hand side,
        one parameter at a time (e.g. ``{ua: [0.9, 1.1], k0: [0.9, 1.1]}`` for the
        reactor's heat transfer and reaction rate).
    scaled_output_step, scaled_input_step : float
        A plant of several loops or an ODE plant: the unmeasured steps on every output
        and every applied input in units of its scale (``plant.y_scale``,
        ``plant.u_scale``), at the run's constant test set-points (0: not run).
    """

    name: str = "robustness"
    gains: list[float] = field(default_factory=lambda: [0.75, 1.0, 1.25])
    time_constants: list[float] = field(default_factory=lambda: [0.7, 1.0, 1.3])
    delays: list[int] = field(default_factory=lambda: [-1, 0, 1])
    output_step: float = 0.5
    input_step: float = 1.4  # 0.5 at the output of the paper plant at steady state
    step_setpoint: float = 3.0
    step_time: int = 150
    parameters: dict[str, list[float]] = field(default_factory=dict)
    scaled_output_step: float = 0.3
    scaled_input_step: float = 0.1

    def __post_init__(self) -> None:
        for name in ("gains", "time_constants"):
            values = getattr(self, name)
            if not values or not all(isinstance(v, int | float) and v > 0 for v in values):
                raise ValueError(f"protocol.{name} must be a non-empty list of numbers > 0")
        if not self.delays or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in self.delays
        ):
            raise ValueError("protocol.delays must be a non-empty list of integers [samples]")
        for name, factors in self.parameters.items():
            if not factors or not all(
                isinstance(v, int | float) and not isinstance(v, bool) and v > 0 for v in factors
            ):
                raise ValueError(
                    f"protocol.parameters.{name} must be a non-empty list of factors > 0"
                )
        if isinstance(self.step_time, bool) or not 0 <= self.step_time < TEST.steps:
            raise ValueError(
                f"protocol.step_time must be a sample of the {TEST.steps}-sample episode, "
                f"got {self.step_time!r}"
            )

    def cells(self) -> list[tuple[float, float, int]]:
        return [(g, f, k) for k in self.delays for g in self.gains for f in self.time_constants]

    def steps(self, test: Protocol = TEST) -> list[Protocol]:
        """The step-disturbance protocols (one episode each) on ``test``'s length and
        scoring, at ``step_setpoint``."""
        base = replace(test, setpoints=[self.step_setpoint], figure_episodes=[0])
        return [
            replace(
                base,
                name=f"{where} step {size:+g}",
                **{f"{prefix}disturbance_size": size, f"{prefix}disturbance_time": self.step_time},
            )
            for where, prefix, size in (
                ("output", "", self.output_step),
                ("input", "input_", self.input_step),
            )
            if size
        ]


def cell_name(gain: float, time_constant: float, delay: int) -> str:
    return f"gain ×{gain:g}, time constant ×{time_constant:g}, dead time {delay:+d}"


def run_grid(
    controller: Controller,
    plant: PlantSpec,
    grid: RobustnessGrid,
    *,
    pi: PIController | None,
    simc: PIController | None = None,
    optimum_horizon: int | None = 30,
    progress: bool | None = None,
    test: Protocol = TEST,
) -> dict:
    """Every cell of ``grid`` and its step disturbances: the mean figures per controller
    (the PIs keep their nominal gains) and the cell's plant; cells whose dead time cannot
    be removed are listed apart. ``progress``: what it is doing on stderr, the plan, an
    estimate and a bar of the cells on a terminal or lines in a log (:class:`GridProgress`;
    None: the bar when stderr is a terminal, False: silent). ``test``: each cell's
    set-points (the public test; a run's own, placed in its training range, for a plant
    with an operating point)."""
    references = {"pi": pi, "simc": simc, "optimum_horizon": optimum_horizon}
    cells, skipped = [], []
    for gain, time_constant, delay in grid.cells():
        name = cell_name(gain, time_constant, delay)
        try:
            cell = plant.perturbed(gain=gain, time_constant=time_constant, delay=delay)
        except ValueError as error:
            skipped.append(f"{name}: {error}")
            continue
        where = {"gain": gain, "time_constant": time_constant, "delay": delay}
        cells.append(GridRun(name, cell, test, where))
    steps = grid.steps(test)
    plan = grid_plan(len(cells), test, steps, len(skipped), controllers(pi, simc, optimum_horizon))
    rows = []
    if cells or steps:
        runs = cells + [GridRun(p.name, plant, p) for p in steps]
        with GridProgress(grid.name, plan, runs, progress) as bar:
            for run in bar.each():
                report, _ = compare(controller, run.plant, run.protocol, **references)
                rows.append(_row(run.name, report, run.plant, **run.where))
    if not rows:
        raise ValueError(
            "protocol=robustness has nothing to run: no cell of the grid can be simulated "
            f"({'; '.join(skipped)}) and both steps are 0"
        )
    judged = next(iter(rows[0]["controllers"]))  # compare puts the judged one first
    return {"grid": asdict(grid), "judged": judged, "cells": rows, "skipped": skipped}


def vector_cells(plant, grid: RobustnessGrid) -> list[tuple[str, dict, object]]:
    """``(name, where, plant)`` of every drifted plant of a plant with several loops
    (one channel, one factor at a time) or of an ODE plant (one parameter, one factor at
    a time), the nominal first; ``plant`` is the reason when a drift cannot be built."""
    cells: list[tuple[str, dict, object]] = [("nominal", {"subject": "nominal"}, plant)]
    if hasattr(plant, "rhs"):  # an ODE: its parameters
        if not grid.parameters:
            raise ValueError(
                "protocol=robustness on an ODE plant drifts parameters of its right-hand "
                f"side: name them, e.g. protocol.parameters='{{ua: [0.9, 1.1]}}' (it has "
                f"{', '.join(sorted(plant.parameters))})"
            )
        for name, factors in grid.parameters.items():
            plant.parameter("protocol.parameters", name)  # a name it has, or the error
            for factor in factors:
                if factor != 1:
                    drift = f"×{factor:g}"
                    where = {"subject": name, "drift": drift, "factor": factor}
                    cells.append(
                        (f"{name} {drift}", where, _drifted(plant.perturbed, name, factor))
                    )
        return cells
    names_y, names_u = plant.y_names, plant.u_names
    for i, j in np.ndindex(plant.n_y, plant.n_u):
        if plant.num[i][j] == (0.0,) or not any(plant.num[i][j]):
            continue
        subject = f"{names_y[i]} ← {names_u[j]}"
        drifts = [(f"gain ×{g:g}", {"gain": g}) for g in grid.gains if g != 1]
        drifts += [
            (f"time constant ×{f:g}", {"time_constant": f}) for f in grid.time_constants if f != 1
        ]
        drifts += [(f"dead time {k:+d}", {"delay": k}) for k in grid.delays if k != 0]
        for drift, change in drifts:
            where = {"subject": subject, "channel": [i, j], "drift": drift, **change}
            cell = _drifted(plant.perturbed, (i, j), **change)
            cells.append((f"{subject}: {drift}", where, cell))
    return cells


def _drifted(make, *args, **kwargs) -> object:
    """The drifted plant, or why it cannot be built (a ``str``)."""
    try:
        return make(*args, **kwargs)
    except ValueError as error:
        return str(error)


def run_vector_grid(
    controller: Controller,
    plant,
    grid: RobustnessGrid,
    test: Protocol,
    *,
    pi,
    optimum_horizon: int | None = 30,
    progress: bool | None = None,
) -> dict:
    """:func:`run_grid` for a plant of several loops or an ODE plant: every cell of
    :func:`vector_cells` on ``test`` (the run's own test set-points), then the scaled
    output and input steps at its constant set-points on the nominal plant."""
    cells = vector_cells(plant, grid)
    constant = [s for s in test.setpoints if np.ndim(s) == 1]  # a vector: held all episode
    base = replace(test, setpoints=constant or list(test.setpoints), figure_episodes=[0])
    scale_y, scale_u = float(plant.y_scale[0]), float(plant.u_scale[0])
    steps = [
        replace(
            base,
            name=f"{where} step {size:+g} × its scale",
            **{
                f"{prefix}disturbance_size": size * scale,
                f"{prefix}disturbance_time": grid.step_time,
            },
        )
        for where, prefix, size, scale in (
            ("output", "", grid.scaled_output_step, scale_y),
            ("input", "input_", grid.scaled_input_step, scale_u),
        )
        if size
    ]
    skipped = [f"{name}: {cell}" for name, _, cell in cells if isinstance(cell, str)]
    built = [GridRun(n, c, test, w) for n, w, c in cells if not isinstance(c, str)]
    plan = grid_plan(len(built), test, steps, len(skipped), controllers(pi, None, optimum_horizon))
    rows = []
    runs = built + [GridRun(p.name, plant, p) for p in steps]
    with GridProgress(grid.name, plan, runs, progress) as bar:
        for run in bar.each():
            try:
                report, _ = compare(
                    controller, run.plant, run.protocol, pi=pi, optimum_horizon=optimum_horizon
                )
            except FloatingPointError as error:  # a drifted ODE that runs away
                if not run.where:  # a step on the nominal plant: a fault, not a drift
                    raise
                skipped.append(f"{run.name}: {error}")
            else:
                rows.append(_means(run.name, report, **run.where))
    return {"grid": asdict(grid), "cells": rows, "skipped": skipped}


def _means(name: str, report: dict, **where) -> dict:
    judged = report.get("judged", RL)  # the controller judged: procrl's, or one from outside
    means = {
        label: {k: c["mean"][k] for k in COLUMNS} for label, c in report["controllers"].items()
    }
    return {
        "cell": name,
        **where,
        "controllers": means,
        "gap_to_pi_pct": report.get("gap_to_pi_pct", {}).get(judged),
        "gap_to_simc_pct": report.get("gap_to_simc_pct", {}).get(judged),
        "gap_to_optimum_pct": report.get("gap_to_optimum_pct", {}).get(judged),
    }


def _row(name: str, report: dict, plant: PlantSpec, **where: float) -> dict:
    row = _means(name, report, **where)
    plant_z = dict(zip(("num", "den"), in_z(plant), strict=True))
    return {"cell": name, **where, "plant": plant_z, **row}


def in_z(plant: PlantSpec) -> tuple[list[float], list[float]]:
    """The discrete transfer function's coefficients (delay and sampling included)."""
    return tuple(
        [float(c) for c in np.asarray(part, dtype=float).ravel()]
        for part in control.tfdata(plant.system)
    )


def region_grid(ranges: dict) -> RobustnessGrid:
    """The drift grid over an identified plant's uncertainty region: the ends of its
    ``plant.randomize`` ranges and the nominal, on every axis (no step disturbances)."""

    def axis(bounds, nominal):
        return sorted({*(bounds or ()), nominal})

    return RobustnessGrid(
        name="identified region",
        gains=axis(ranges.get("gain"), 1.0),
        time_constants=axis(ranges.get("time_constant"), 1.0),
        delays=[int(k) for k in axis(ranges.get("delay"), 0)],
        output_step=0.0,
        input_step=0.0,
    )


def region_text(ranges: dict) -> str:
    """An uncertainty region as a reader takes it in: ``gain ×0.95…1.05, …``."""
    names = {"gain": "gain ×", "time_constant": "time constant ×", "delay": "dead time "}
    parts = []
    for key, name in names.items():
        bounds = ranges.get(key)
        if bounds:
            low, high = (f"{v:+d}" if key == "delay" else f"{v:g}" for v in bounds)
            parts.append(f"{name}{low}…{high}")
    return ", ".join(parts) or "the nominal plant only"


def markdown(result: dict) -> str:
    """One row per cell: each controller's return and steady-state error; then the cells
    of the identified plant's uncertainty region, where the run has one."""
    judged = result.get("judged", RL)
    lines = _cell_table(result["cells"], judged)
    lines += [f"\nnot run: {s}" for s in result["skipped"]]
    region = result.get("identified_region")
    if region:
        lines += [f"\nthe identified uncertainty region ({region_text(region['ranges'])}):\n"]
        lines += _cell_table(region["cells"], judged)
        lines += [f"\nnot run: {s}" for s in region["skipped"]]
    return "\n".join(lines)


def _cell_table(rows: list[dict], judged: str = RL) -> list[str]:
    present = rows[0]["controllers"] if rows else {}
    labels = [c for c in (judged, PI, SIMC, OPTIMUM) if c in present]
    errors = [c for c in (judged, PI, SIMC) if c in present]
    gaps = [
        (k, t)
        for k, t in (("gap_to_pi_pct", "PI"), ("gap_to_simc_pct", "SIMC"))
        if rows and rows[0].get(k) is not None
    ]
    header = ["cell", *(f"{c} return" for c in labels), *(f"{c} ss err" for c in errors)]
    header += [f"{judged} vs {title} [%]" for _, title in gaps]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        figures = row["controllers"]
        cells = [row["cell"], *(f"{figures[c]['return']:.2f}" for c in labels)]
        cells += [f"{figures[c]['ss_err']:.3f}" for c in errors]
        cells += ["" if row.get(k) is None else f"{row[k]:+.1f}" for k, _ in gaps]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def write(result: dict, directory: Path) -> list[Path]:
    """``robustness.json``, ``robustness.md`` and ``robustness.png`` in ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = [directory / f"{ROBUSTNESS_STEM}.{ext}" for ext in ("json", "md", "png")]
    paths[0].write_text(json.dumps(result, indent=2))
    paths[1].write_text(markdown(result) + "\n")
    with_pi = any(r["gap_to_pi_pct"] is not None for r in result["cells"])
    if with_pi and any("drift" in r for r in result["cells"]):  # several loops, an ODE
        drift_map(result).savefig(paths[2], dpi=110)
        return paths
    if with_pi and any("gain" in r for r in result["cells"]):  # the map shows the PI gap
        heat_map(result).savefig(paths[2], dpi=110)
        return paths
    return paths[:2]


def register_config() -> None:
    """Make the grid the ``protocol=robustness`` option of procrl.reports.evaluate."""
    ConfigStore.instance().store(group="protocol", name="robustness", node=RobustnessGrid)
