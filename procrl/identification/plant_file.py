"""An identified model as the plant config ``procrl.train`` takes: the sampled model in
``z`` at its nominal, the actuator limits in deviations from the operating point, the
operating point and the record's units (what the controller speaks), ``plant.randomize``
ranges from the fit's confidence region; beside it, the set-points to train for."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from procrl.cli import FULL_STRUCTURE, SETPOINTS, STRUCTURES
from procrl.identification.fit import Identification
from procrl.identification.record import Record
from procrl.plant.spec import PlantSpec
from procrl_runtime import OperatingPoint

PLANT_OPTION = "identified"  # the plant group option: plant=identified
# the structure options a plant file's structure settings are written for (conf/config.yaml:
# optional plant_structure: ${plant}_${structure}); experiment=robust chooses the full one
STRUCTURE_OPTIONS = ("internal_model", FULL_STRUCTURE)
SETPOINT_MARGIN = 0.1  # the trained set-points reach this share of the PV's span beyond it
# the trim's band per unit of the trained set-points' span: the paper plant's 0.02 on 0…5
TRIM_BAND_PER_SPAN = 0.004
MOST_DEAD_TIME_SHIFT = 1  # the training family's widest dead-time change [samples]


@dataclass(frozen=True)
class Uncertainty:
    """How the fit's confidence region becomes the training family.

    Each half-width is ``max(widen · confidence · σ, floor)``, relative to the nominal
    for the gain and the (slowest) time constant, in samples for the dead time. The
    nominal model holds the fitted dead time, fraction of a sample included; the family
    adds whole samples to it, a neighbour ``±k`` only where the dead time's half-width
    reaches ``k`` (the fit cannot tell it from the estimate), and at most
    :data:`MOST_DEAD_TIME_SHIFT` (the robustness grid's ±1): a fit whose dead time is
    barely determined (a second lag trading off with it) does not make the family
    span dozens of samples.

    Parameters
    ----------
    confidence : float > 0
        Standard errors on either side of the estimate (2: about 95 %).
    widen : float >= 1
        Factor on that region: the standard errors hold the noise's share of the error
        only, not the model's structure (a second-order process fitted by a first-order
        model) nor the process drifting after the record.
    gain, time_constant : float >= 0
        Least relative half-widths of the gain and time-constant factors.
    dead_time : float >= 0
        Least half-width of the dead time [samples]: 1 keeps the ±1-sample neighbours
        in the family whatever the fit says; 0 (default) lets the record decide.
    """

    confidence: float = 2.0
    widen: float = 2.0
    gain: float = 0.05
    time_constant: float = 0.1
    dead_time: float = 0.0

    def __post_init__(self) -> None:
        for name in ("confidence", "widen", "gain", "time_constant", "dead_time"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or value < 0:
                raise ValueError(f"uncertainty.{name} must be a number >= 0, got {value!r}")
        if self.confidence <= 0 or self.widen < 1:
            raise ValueError(
                f"uncertainty.confidence must be > 0 and uncertainty.widen >= 1, got "
                f"{self.confidence} and {self.widen}"
            )

    def ranges(self, fit: Identification) -> dict:
        """``plant.randomize``: factors on the gain and time constant, dead-time samples."""
        model, std, scale = fit.model, fit.std, self.widen * self.confidence
        # plain floats: numpy's scalars have no YAML form
        gain = float(max(scale * std["gain"] / abs(model.gain), self.gain))
        tau = float(max(scale * std["time_constant"] / model.time_constants[0], self.time_constant))
        sigma = std["dead_time"] / model.dt
        dead = float(max(scale * sigma if math.isfinite(sigma) else math.inf, self.dead_time))
        shift = math.floor(min(dead, MOST_DEAD_TIME_SHIFT) + 1e-9)
        removable = model.delay_samples  # more would make θ negative: a plant ahead of u
        return {
            "gain": [round(max(1.0 - gain, 0.05), 4), round(1.0 + gain, 4)],
            "time_constant": [round(max(1.0 - tau, 0.05), 4), round(1.0 + tau, 4)],
            "delay": [-min(shift, removable), shift],
        }


def nominal_plant(
    fit: Identification, record: Record, u_min: float, u_max: float, *, u0: float | None = None
) -> PlantSpec:
    """The identified model sampled at the record's period, in deviations: its input
    ``u - u0`` within ``[u_min - u0, u_max - u0]`` (``u0``: the operating point's input,
    the record's first by default)."""
    u0 = record.u0 if u0 is None else u0
    num, den, delay = fit.model.discrete()
    return PlantSpec(
        num=[float(c) for c in num[1:]],  # num[0] = 0: the same degree as den, less one
        den=[float(c) for c in den],
        dt=record.dt,
        delay=delay,
        u_min=u_min - u0,
        u_max=u_max - u0,
    )


def operating_point(fit: Identification, record: Record) -> OperatingPoint:
    """The record's operating point (its first input and the fitted output there) with
    the names and units of its columns."""
    return OperatingPoint(
        u=record.u0,
        y=float(fit.y0),
        u_name=record.u_name,
        y_name=record.y_name,
        u_unit=record.u_unit,
        y_unit=record.y_unit,
        time_unit=record.time_unit,
    )


def default_setpoints(
    fit: Identification, record: Record, u_min: float, u_max: float
) -> tuple[float, float]:
    """The set-points to train for [y unit]: the span of the model's output over the
    record (the PV's range without its noise), widened by :data:`SETPOINT_MARGIN` of that
    span on each side, within what the process holds at steady state inside the
    actuator's limits."""
    low, high = float(np.min(fit.simulated)), float(np.max(fit.simulated))
    margin = SETPOINT_MARGIN * max(high - low, 1e-9)
    gain = fit.model.gain
    reach = sorted(fit.y0 + gain * (u - record.u0) for u in (u_min, u_max))
    low, high = max(low - margin, reach[0]), min(high + margin, reach[1])
    digits = max(0, 3 - math.floor(math.log10(max(high - low, 1e-12))))
    return round(low, digits), round(high, digits)


def setpoint_yaml(
    low: float, high: float, point: OperatingPoint, *, integer: bool = False, why: str = ""
) -> str:
    """The set-point option beside the plant option: what ``plant=<its file>`` trains
    for unless ``setpoint.low/high=`` say otherwise; ``integer``: whole set-points only
    (a deployed controller's, kept for its fine-tune); ``why``: where they come from,
    for the file's comment (default: the record's range widened)."""
    widened = f"its range in the record widened by {SETPOINT_MARGIN:.0%} of its span on each side"
    why = why or widened
    unit = f" [{point.y_unit}]" if point.y_unit else ""
    return "\n".join(
        [
            "# @package setpoint",
            f"# The set-points {point.y_name} is trained for{unit}, in the record's units:",
            f"# {why}",
            "# (procrl.identify; override with setpoint.low=, setpoint.high=).",
            f"low: {low!r}",
            f"high: {high!r}",
            f"integer: {'true' if integer else 'false'}",
            "",
        ]
    )


def structure_yaml(low: float, high: float, mismatch_filter: float, trim_band: float | None) -> str:
    """The structure's settings beside the plant option, for ``structure=internal_model``
    and ``structure=internal_model_full`` (every key of the structure, its schema named
    first): the trim's band in the PV's units (:data:`TRIM_BAND_PER_SPAN` of the
    set-points' span unless given), and the mismatch filter the shipped controller runs
    (trained unfiltered)."""
    band = trim_band if trim_band is not None else TRIM_BAND_PER_SPAN * (high - low)
    return "\n".join(
        [
            "# @package structure",
            "# The internal-model structure's settings for this plant (procrl.identify; every",
            "# structure.<key>= overrides): the trim integrates the error clipped to",
            f"# ±trim_band, {TRIM_BAND_PER_SPAN:g} of the set-points' span; the shipped "
            "controller low-passes the",
            "# plant-model mismatch over mismatch_filter samples against the sensor's noise",
            "# (its training runs unfiltered).",
            "defaults:",
            "  - /structure/internal_model_full_schema@_here_  # every key of the structure",
            "  - _self_",
            f"trim_band: {float(f'{band:.4g}')!r}",
            f"mismatch_filter: {float(mismatch_filter)!r}",
            "training_mismatch_filter: 0.0",
            "",
        ]
    )


def plant_config(
    nominal: PlantSpec, randomize: dict, identification: Path, point: OperatingPoint
) -> dict:
    """The plant group option's keys (after its defaults list)."""
    return {
        "_target_": "procrl.plant.spec.PlantSpec",
        "num": list(nominal.num),
        "den": list(nominal.den),
        "dt": nominal.dt,
        "delay": nominal.delay,
        "u_min": nominal.u_min,
        "u_max": nominal.u_max,
        "allow_unstable": False,
        "randomize": randomize,
        "identification": str(identification),
        "operating_point": point.as_dict(),
    }


def plant_yaml(fit: Identification, record: Record, config: dict, uncertainty: Uncertainty) -> str:
    """The plant option's text: a header an engineer can read, then the config."""
    model, std, point = fit.model, fit.std, config["operating_point"]
    taus = ", ".join(f"{t:.4g}" for t in model.time_constants)
    header = [
        f"# Identified by procrl.identify from {record.source} ({record.samples} samples every "
        f"{record.dt:g}): {model.kind}",
        f"#   {model.describe()}",
        f"#   K = {model.gain:.4g} ± {std['gain']:.2g}, τ = {taus} "
        f"(± {std['time_constant']:.2g}), θ = {model.dead_time:.4g} ± {std['dead_time']:.2g}",
        "# sampled by zero-order hold, in deviations from the operating point",
        f"#   {record.u_name} = {point['u']:g}, {record.y_name} = {point['y']:.4g} "
        "(operating_point): num, den,",
        f"#   u_min and u_max are relative to it (the actuator's {config['u_min'] + point['u']:g} "
        f"… {config['u_max'] + point['u']:g});",
        "#   the controller, set-points, serve and the figures speak the record's units.",
        f"# randomize: the confidence region (± {uncertainty.confidence:g} σ) widened "
        f"{uncertainty.widen:g}×, at least",
        f"#   ± {uncertainty.gain:g} (gain), ± {uncertainty.time_constant:g} (time constant); "
        "whole samples of dead time",
        f"#   where that region reaches them (at most ± {MOST_DEAD_TIME_SHIFT}; procrl.identify's "
        "uncertainty.*).",
        "defaults:",
        "  - identified_schema  # the typed keys (procrl.schemas)",
        "  - _self_",
        "",
    ]
    return "\n".join(header) + yaml.safe_dump(
        config, sort_keys=False, allow_unicode=True, default_flow_style=None
    )


def write_plant(folder: Path, text: str, setpoints: str, structure: str) -> list[Path]:
    """``<folder>/plant/identified.yaml``, its set-points
    ``<folder>/plant_setpoints/identified.yaml`` and its structure's settings
    ``<folder>/plant_structure/identified_<option>.yaml`` for each of
    :data:`STRUCTURE_OPTIONS` (hydra reads the one of the structure chosen): hydra finds a
    group's options in a folder of that name of a search-path entry, so
    ``plant=<folder>/plant/identified.yaml`` (procrl.cli's spelling of
    ``hydra.searchpath=[file://<folder>] plant=identified``) trains on all of them."""
    files = [
        (folder / "plant" / f"{PLANT_OPTION}.yaml", text),
        (folder / SETPOINTS / f"{PLANT_OPTION}.yaml", setpoints),
        *((folder / STRUCTURES / f"{PLANT_OPTION}_{o}.yaml", structure) for o in STRUCTURE_OPTIONS),
    ]
    for target, content in files:
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(content)
    return [target for target, _ in files]
