"""The plant server's settings, checked before anything is built: the faults to
inject, the set-point changes an operator makes, the security; and what a plant served
over OPC UA must offer (:class:`Plant`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from omegaconf import DictConfig, OmegaConf

from procrl_runtime.opcua import Security, check_endpoint, credentials


class PlantServerError(ValueError):
    """A plant server request that cannot be carried out (bad setting)."""


class Plant(Protocol):
    """A plant the server steps one sample per period: procrl's simulated process env
    (``python -m procrl.plant_server``) or a model a controller records
    (:class:`procrl_runtime.model_plant.ModelPlant`)."""

    vector: bool  # several outputs or inputs (nodes named by the plant), or one loop
    u: list[float]  # the inputs applied last, in the plant's units
    u_min: list[float]
    u_max: list[float]

    @property
    def names(self) -> dict[str, list[str]]: ...  # "y", "y_aux", "u": the signals' names

    @property
    def measured(self) -> list[float]: ...  # every measured output, tracked ones first

    @property
    def y_start(self) -> list[float]: ...  # the tracked outputs at the start

    @property
    def sample(self) -> int: ...

    @property
    def description(self) -> str: ...  # one line: what is served

    def step(self, u: Sequence[float]) -> list[float]: ...


@dataclass(frozen=True)
class Fault:
    """From sample ``at`` on: ``y`` published instead of the output for ``samples``
    samples, or the server frozen for ``stall`` seconds (no answer to anyone)."""

    at: int
    samples: int = 1
    y: float | None = None
    stall: float | None = None

    @classmethod
    def from_config(cls, index: int, node: Any) -> Fault:
        where = f"faults[{index}]"
        if not isinstance(node, dict) or "at" not in node:
            raise PlantServerError(
                f"{where}={node!r}: write {{at: <sample>, y: .nan}} or {{at: <sample>, stall: <s>}}"
            )
        unknown = set(node) - {"at", "samples", "y", "stall"}
        if unknown:
            raise PlantServerError(
                f"{where} has unknown keys {sorted(unknown)}: at, samples, y, stall"
            )
        at, samples = node["at"], node.get("samples", 1)
        for name, value in (("at", at), ("samples", samples)):
            if isinstance(value, bool) or not isinstance(value, int) or value < (name == "samples"):
                raise PlantServerError(
                    f"{where}.{name}={value!r} must be a whole number >= {int(name == 'samples')}"
                )
        y, stall = node.get("y"), node.get("stall")
        if (y is None) == (stall is None):
            raise PlantServerError(
                f"{where} needs exactly one of y (a value to publish) or stall (seconds)"
            )
        if y is not None:
            if isinstance(y, str):  # YAML's .nan, as hydra's override grammar passes it
                y = y.lower().lstrip(".")
            try:
                y = float(y)
            except (TypeError, ValueError):
                raise PlantServerError(f"{where}.y={y!r} must be a number or nan") from None
        if stall is not None and (
            isinstance(stall, bool) or not isinstance(stall, int | float) or stall <= 0
        ):
            raise PlantServerError(f"{where}.stall={stall!r} must be > 0 [seconds]")
        return cls(at=at, samples=samples, y=y, stall=None if stall is None else float(stall))


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise PlantServerError(f"{name}={value!r} must be a finite number")
    return float(value)


def _whole(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise PlantServerError(f"{name}={value!r} must be a whole number >= {low}")
    return value


def check(
    cfg: DictConfig,
) -> tuple[list[Fault], Security, tuple[str, str] | None, list[tuple[int, list[float]]]]:
    """Every setting but the plant's own (``procrl.rl.pipeline.make_plant`` checks those),
    before anything is built: the faults, the security and its credentials, the
    set-point changes."""
    listed = OmegaConf.to_container(cfg.faults) if OmegaConf.is_list(cfg.faults) else None
    if listed is None:
        raise PlantServerError(
            f"faults={cfg.faults!r} must be a list, e.g. '[{{at: 60, y: .nan}}]'"
        )
    faults = [Fault.from_config(i, f) for i, f in enumerate(listed)]
    if not _finite("period", cfg.period) > 0:
        raise PlantServerError(f"period={cfg.period!r} must be > 0 [seconds]")
    check_endpoint(str(cfg.endpoint))
    for name in ("disturbance.size", "input_disturbance.size"):
        _finite(name, OmegaConf.select(cfg, name))
    initial = cfg.initial_setpoint
    for value in OmegaConf.to_container(initial) if OmegaConf.is_list(initial) else [initial]:
        if value is not None:
            _finite("initial_setpoint", value)
    if _finite("noise_std", cfg.noise_std) < 0:
        raise PlantServerError(f"noise_std={cfg.noise_std} must be >= 0")
    for name in ("disturbance.time", "input_disturbance.time", "seed"):
        _whole(name, OmegaConf.select(cfg, name), 0)
    if cfg.steps is not None:
        _whole("steps", cfg.steps, 1)
    if not isinstance(cfg.wait_for_client, bool):
        raise PlantServerError(f"wait_for_client={cfg.wait_for_client!r} must be true or false")
    changes = setpoint_changes(cfg)
    security = Security.from_config(OmegaConf.to_container(cfg.security, resolve=True))
    return faults, security, credentials(security), changes


def disturbances(cfg: DictConfig) -> dict[str, float | int]:
    """The noise and the steps on the outputs and the inputs, as every plant the server
    steps takes them (``noise_std``, ``output_step``, ``output_step_time``,
    ``input_step``, ``input_step_time``)."""
    return {
        "noise_std": float(cfg.noise_std),
        "output_step": float(cfg.disturbance.size),
        "output_step_time": int(cfg.disturbance.time),
        "input_step": float(cfg.input_disturbance.size),
        "input_step_time": int(cfg.input_disturbance.time),
    }


def setpoint_changes(cfg: DictConfig) -> list[tuple[int, list[float]]]:
    """``setpoint_changes``: ``(sample, values)`` in time order, the set-point nodes
    written by the server at those samples (an operator on a test bench)."""
    node = cfg.get("setpoint_changes", [])
    listed = OmegaConf.to_container(node) if OmegaConf.is_list(node) else None
    if listed is None:
        raise PlantServerError(
            f"setpoint_changes={node!r} must be a list, e.g. '[{{at: 50, value: 3}}]'"
        )
    changes = []
    for index, change in enumerate(listed):
        where = f"setpoint_changes[{index}]"
        if not isinstance(change, dict) or set(change) != {"at", "value"}:
            raise PlantServerError(f"{where}={change!r}: write {{at: <sample>, value: <number>}}")
        _whole(f"{where}.at", change["at"], 0)
        values = change["value"] if isinstance(change["value"], list) else [change["value"]]
        changes.append((change["at"], [_finite(f"{where}.value", v) for v in values]))
    return sorted(changes, key=lambda change: change[0])


def initial_setpoints(value: Any, plant: Plant) -> list[float]:
    """The set-point nodes' values at start: ``initial_setpoint`` (a number for every
    tracked output, or a list of one each), null: the outputs at the start."""
    if OmegaConf.is_list(value):
        value = OmegaConf.to_container(value)
    n_y = len(plant.names["y"])
    if value is None:
        return plant.y_start
    values = list(value) if isinstance(value, list) else [value] * n_y
    if len(values) != n_y or any(v is None for v in values):
        raise PlantServerError(
            f"initial_setpoint={value!r}: give a number, or one per tracked output "
            f"({n_y}: {', '.join(plant.names['y'])})"
        )
    return [float(v) for v in values]
