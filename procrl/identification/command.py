"""``python -m procrl.identify data=<csv> u_min=… u_max=…``: the record checked, the
model fitted (:mod:`procrl.identification.fit`), and ``out/`` written: the plant option
``plant/identified.yaml``, ``identification.json`` and ``fit.png``; then the one line that
trains on it. Bad data is refused before anything is written: exit 2, one line.
"""

from __future__ import annotations

import json
import math
import shlex
import sys
import time
from importlib.metadata import version
from pathlib import Path

import hydra
import matplotlib
from omegaconf import DictConfig, OmegaConf

from procrl.baselines.simc import fit_fopdt, simc_from_fopdt
from procrl.cli import check_overrides
from procrl.files import CONF_DIR
from procrl.identification.fit import identify
from procrl.identification.plant_file import (
    Uncertainty,
    default_setpoints,
    nominal_plant,
    operating_point,
    plant_config,
    plant_yaml,
    setpoint_yaml,
    structure_yaml,
    write_plant,
)
from procrl.identification.record import DataError, Record, check_record, read_csv
from procrl.identification.serve_log import (
    Deployed,
    deployed_run,
    is_serve_log,
    read_serve_log,
)
from procrl.plant.family import PlantRandomization
from procrl_runtime import OperatingPoint

PROG = "procrl.identify"
REPORT_FILE = "identification.json"
FIGURE_FILE = "fit.png"


def run(cfg: DictConfig) -> dict:
    """Identify the record of ``cfg`` and write ``cfg.out``; returns the report."""
    if OmegaConf.is_missing(cfg, "data"):
        raise DataError(f"data= is required: python -m {PROG} data=<csv> u_min=<low> u_max=<high>")
    started = time.perf_counter()
    record, deployed = _record(cfg)
    u_min, u_max = _limits(cfg, deployed)
    check_record(record, u_min, u_max)
    fit = identify(
        record,
        kind=cfg.model,
        validation_fraction=cfg.validation_fraction,
        max_dead_time=cfg.max_dead_time,
        drift=cfg.drift,
        progress=lambda line: print(f"{PROG}: {line}", flush=True),
    )
    try:
        uncertainty = Uncertainty(**OmegaConf.to_container(cfg.uncertainty))
        point = operating_point(fit, record)
        if deployed is not None:  # the deployed controller's: its networks' deviations
            point = _at_deployed_point(point, deployed)
        nominal = nominal_plant(fit, record, u_min, u_max, u0=point.u)
        ranges = uncertainty.ranges(fit)
        PlantRandomization.from_config(ranges, nominal)
    except (TypeError, ValueError) as error:
        raise DataError(str(error)) from None
    setpoints = _setpoints(cfg, fit, record, u_min, u_max, deployed)
    integer = bool(deployed.setpoint.get("integer")) if deployed is not None else False
    out = Path(cfg.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    config = plant_config(nominal, ranges, out / REPORT_FILE, point)
    written = write_plant(
        out,
        plant_yaml(fit, record, config, uncertainty),
        setpoint_yaml(
            *setpoints,
            point,
            integer=integer,
            why="" if deployed is None else f"the deployed controller's ({deployed.run})",
        ),
        structure_yaml(*setpoints, cfg.mismatch_filter, cfg.trim_band),
    )
    path = written[0]
    report = _report(cfg, record, fit, nominal, ranges, uncertainty, started, (u_min, u_max))
    report["operating_point"] = point.as_dict()  # the record's u, y, their names and units
    report["setpoints"] = {"low": setpoints[0], "high": setpoints[1], "integer": integer}
    report["deployed"] = None if deployed is None else str(deployed.run)
    (out / REPORT_FILE).write_text(json.dumps(report, indent=2) + "\n")
    matplotlib.use("Agg")
    from procrl.identification.figure import fit_figure  # matplotlib's backend chosen first

    fit_figure(record, fit).savefig(out / FIGURE_FILE, dpi=110)
    report["files"] = [str(p) for p in (*written, out / REPORT_FILE, out / FIGURE_FILE)]
    report["plant_file"] = str(path)
    return report


def _record(cfg: DictConfig) -> tuple[Record, Deployed | None]:
    """The record of ``cfg.data`` (a plant's export, or a serve run's ``samples.csv``)
    and the deployed controller's training run (``init=``, or the one a serve log's
    folder names; None for neither)."""
    keys = dict(jitter=cfg.jitter, gap=cfg.gap, min_segment=cfg.min_segment)
    if is_serve_log(cfg.data):
        deployed = deployed_run(cfg.data, cfg.init)
        dt = deployed.dt if deployed is not None else cfg.dt
        names = deployed.operating_point if deployed is not None else None
        return read_serve_log(cfg.data, dt=dt, names=names, **keys), deployed
    record = read_csv(
        cfg.data,
        time=cfg.time,
        u=cfg.u,
        y=cfg.y,
        dt=cfg.dt,
        encoding=cfg.encoding,
        sep=cfg.sep,
        decimal=cfg.decimal,
        **keys,
    )
    return record, (deployed_run(cfg.data, cfg.init) if cfg.init is not None else None)


def _limits(cfg: DictConfig, deployed: Deployed | None) -> tuple[float, float]:
    """The actuator's limits: ``u_min=``/``u_max=``, else the deployed controller's."""
    limits = {}
    for key in ("u_min", "u_max"):
        if not OmegaConf.is_missing(cfg, key):
            limits[key] = cfg[key]
        elif deployed is not None:
            limits[key] = getattr(deployed, key)
        else:
            raise DataError(
                f"{key}= is required: python -m {PROG} data=<csv> u_min=<low> u_max=<high>"
            )
    if deployed is not None and (limits["u_min"], limits["u_max"]) != (
        deployed.u_min,
        deployed.u_max,
    ):
        raise DataError(
            f"u_min={limits['u_min']}, u_max={limits['u_max']} differ from the deployed "
            f"controller's {deployed.u_min:g} … {deployed.u_max:g} ({deployed.run}): its "
            "networks are scaled by them; leave u_min= and u_max= out to fine-tune it"
        )
    return limits["u_min"], limits["u_max"]


def _at_deployed_point(point: OperatingPoint, deployed: Deployed) -> OperatingPoint:
    """The deployed controller's operating point (its networks work in deviations from
    it and are scaled by the set-points' distance from it), with the record's names and
    units where it has none. Where the identified model's output at its input differs
    from its output, the difference is an output offset, the trim's to remove."""
    given = deployed.operating_point or {}
    return OperatingPoint(
        u=deployed.u0,
        y=float(given.get("y", 0.0)),
        u_name=given.get("u_name", point.u_name),
        y_name=given.get("y_name", point.y_name),
        u_unit=given.get("u_unit", point.u_unit),
        y_unit=given.get("y_unit", point.y_unit),
        time_unit=given.get("time_unit", point.time_unit),
    )


def _setpoints(
    cfg: DictConfig, fit, record, u_min: float, u_max: float, deployed: Deployed | None
) -> tuple[float, float]:
    """The set-points to train for [y unit]: ``setpoint.low/high`` where given, else the
    deployed controller's (its networks are scaled by their span), else the PV's range in
    the record widened (:func:`default_setpoints`)."""
    if deployed is not None:
        low, high = float(deployed.setpoint["low"]), float(deployed.setpoint["high"])
    else:
        low, high = default_setpoints(fit, record, u_min, u_max)
    given = {k: cfg.setpoint[k] for k in ("low", "high") if cfg.setpoint[k] is not None}
    for key, value in given.items():
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise DataError(
                f"setpoint.{key} must be a number in {record.y_name}'s units, got {value!r}"
            )
    low, high = float(given.get("low", low)), float(given.get("high", high))
    if not low < high:
        raise DataError(f"setpoint.low = {low:g} must be below setpoint.high = {high:g}")
    return low, high


def _report(cfg, record, fit, nominal, ranges, uncertainty, started, limits) -> dict:
    gain, dead_time, time_constant = fit_fopdt(nominal)
    simc = simc_from_fopdt(gain, dead_time, time_constant, nominal)
    return {
        "procrl": version("procrl"),
        "data": record.summary(),
        "u_limits": [float(limits[0]), float(limits[1])],
        **fit.as_dict(),
        "plant": {
            "num": list(nominal.num),
            "den": list(nominal.den),
            "delay": nominal.delay,
            "dt": nominal.period,
            "u_min": nominal.u_min,
            "u_max": nominal.u_max,
        },
        "randomize": ranges,
        "uncertainty": {k: getattr(uncertainty, k) for k in uncertainty.__dataclass_fields__},
        "simc_pi": {
            "kp": simc.kp,
            "ki": simc.ki,
            "tau_c": dead_time + nominal.period / 2,
            "from_fopdt": {"gain": gain, "time_constant": time_constant, "dead_time": dead_time},
        },
        "seconds": time.perf_counter() - started,
    }


def train_command(plant_file: Path, deployed: str | None = None) -> str:
    """The ``procrl.train`` line that trains on the identified plant, from any folder:
    the plant file by its absolute path (its set-points and structure lie beside it);
    with the ``deployed`` controller's run, the fine-tune of that controller
    (``experiment=fine_tune``)."""
    tail = [] if deployed is None else [f"init={deployed}", "experiment=fine_tune"]
    return shlex.join(["python", "-m", "procrl.train", f"plant={plant_file}", *tail])


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="identify")
def main(cfg: DictConfig) -> None:
    """Hydra entry point: writes ``out/`` and prints the training command, or exits 2
    with one line naming the problem (nothing written)."""
    try:
        report = run(cfg)
    except DataError as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        sys.exit(2)
    fits = report["fit_percent"]
    held = f", held out {fits['validation']:.1f} %" if fits["validation"] is not None else ""
    std, values = report["std"], report["parameters"]
    print(f"{PROG}: {report['description']}  (fit {fits['estimation']:.1f} %{held})")
    for note in report["data"].get("notes", []):  # what the reader changed, as it read
        print(f"  read: {note}")
    print(
        f"  K = {values['gain']:.4g} ± {std['gain']:.2g}, τ = {values['time_constant']:.4g} ± "
        f"{std['time_constant']:.2g}, θ = {values['dead_time']:.4g} ± {std['dead_time']:.2g}; "
        f"SIMC PI kp {report['simc_pi']['kp']:.4g}, ki {report['simc_pi']['ki']:.4g}"
    )
    trend = report["drift"]
    if trend["slope"] is not None:
        verdict = "kept" if trend["kept"] else "not significant, left out"
        print(f"  drift {trend['slope']:.3g} ± {trend['std']:.2g} per time unit ({verdict})")
    if report["whiteness"]["warning"] is not None:
        print(f"{PROG}: warning: {report['whiteness']['warning']}", file=sys.stderr)
    point, setpoints = report["operating_point"], report["setpoints"]
    y_unit = f" {point['y_unit']}" if point["y_unit"] else ""
    u_unit = f" {point['u_unit']}" if point["u_unit"] else ""
    print(
        f"  operating point {point['u_name']} = {point['u']:g}{u_unit}, {point['y_name']} = "
        f"{point['y']:.4g}{y_unit}; set-points trained for {setpoints['low']:g} … "
        f"{setpoints['high']:g}{y_unit}: the controller takes and returns these units"
    )
    for path in report["files"]:
        print(f"  written: {path}")
    print(train_command(Path(report["plant_file"]), report["deployed"]))


def cli() -> None:
    """``python -m procrl.identify``: procrl's own message for a mistyped key, then hydra."""
    check_overrides(PROG, "identify", sys.argv[1:])
    main()
