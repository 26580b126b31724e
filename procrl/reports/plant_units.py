"""A controller that speaks a plant's units, judged by simulations in deviations: its
protocols and grid moved to the deviations from its operating point, and the plant it is
judged on checked to share that point (:mod:`procrl.reports.evaluate`'s)."""

from __future__ import annotations

from dataclasses import replace

from omegaconf import DictConfig

from procrl.config import ConfigError, build
from procrl.plant.build import make_operating_point, make_protocols, training_setpoints
from procrl.plant.protocol import TEST_SETPOINTS, Protocol
from procrl.plant.spec import PlantSpec
from procrl.reports.robustness import RobustnessGrid
from procrl_runtime import OperatingPoint


class UnitsError(ValueError):
    """A protocol or plant that does not fit the controller's operating point."""


def in_deviations(
    protocol: Protocol, point: OperatingPoint, run_cfg: DictConfig | None, plant: PlantSpec
) -> Protocol:
    """The protocol of a controller that speaks a plant's units, as the simulation in
    deviations runs it: the run's own test (placed in its training set-points) unless
    ``protocol.setpoints`` names others, given in the plant's units."""
    if list(protocol.setpoints) != list(TEST_SETPOINTS):
        shifted = [shift(v, -point.y) for v in protocol.setpoints]
        return replace(protocol, setpoints=shifted)
    if run_cfg is None:
        raise UnitsError(
            "a controller in a plant's units is evaluated from its run directory, or on "
            "set-points given in those units (protocol.setpoints=[...])"
        )
    setpoints = training_setpoints(build(run_cfg.setpoint), point)
    _, test = make_protocols(plant, setpoints, point)
    return replace(protocol, setpoints=test.setpoints, figure_episodes=test.figure_episodes)


def grid_in_deviations(
    grid: RobustnessGrid, point: OperatingPoint, run_cfg: DictConfig | None, plant: PlantSpec
) -> tuple[RobustnessGrid, Protocol, str | None]:
    """The drift grid of a controller in a plant's units: each cell on the run's own test,
    the steps at ``step_setpoint`` (the plant's units; the middle of the trained range
    where it lies outside it, with a note that says so)."""
    test = in_deviations(Protocol(), point, run_cfg, plant)
    values = [v for s in test.setpoints for v in (s if isinstance(s, list) else [s])]
    low, high = min(values), max(values)
    setpoint, note = grid.step_setpoint - point.y, None
    if not low <= setpoint <= high:
        setpoint = round((low + high) / 2, 6)
        note = (
            f"the steps at set-point {setpoint + point.y:g} (protocol.step_setpoint="
            f"{grid.step_setpoint:g} lies outside the trained {low + point.y:g} … "
            f"{high + point.y:g})"
        )
    return replace(grid, step_setpoint=setpoint), test, note


def shift(value, by: float):
    """A set-point, a schedule of them or a bound (one per input), moved by ``by``."""
    if isinstance(value, list | tuple):
        return [shift(v, by) for v in value]
    return float(value) + by


def check_units(point: OperatingPoint | None, node: DictConfig) -> None:
    """Refuse a plant whose operating point is not the controller's: the rollout moves the
    simulation's deviations by the controller's point, so another would bias every sample."""
    try:
        plant_point = make_operating_point(node)
    except ConfigError as error:
        raise UnitsError(str(error)) from None
    if point is not None and plant_point is not None and plant_point != point:
        raise UnitsError(
            f"the plant's operating point ({plant_point.u_name} = {plant_point.u:g}, "
            f"{plant_point.y_name} = {plant_point.y:g}) is not the controller's "
            f"({point.u_name} = {point.u:g}, {point.y_name} = {point.y:g}): evaluate on the "
            "run's own plant, with plant.<field>= overrides for a drifted one"
        )
