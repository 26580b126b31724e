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
from procrl.identification.record import DataError, check_record, read_csv
from procrl.plant.family import PlantRandomization

PROG = "procrl.identify"
REPORT_FILE = "identification.json"
FIGURE_FILE = "fit.png"


def run(cfg: DictConfig) -> dict:
    """Identify the record of ``cfg`` and write ``cfg.out``; returns the report."""
    for key in ("data", "u_min", "u_max"):
        if OmegaConf.is_missing(cfg, key):
            raise DataError(
                f"{key}= is required: python -m {PROG} data=<csv> u_min=<low> u_max=<high>"
            )
    started = time.perf_counter()
    record = read_csv(
        cfg.data,
        time=cfg.time,
        u=cfg.u,
        y=cfg.y,
        dt=cfg.dt,
        encoding=cfg.encoding,
        sep=cfg.sep,
        decimal=cfg.decimal,
        jitter=cfg.jitter,
        gap=cfg.gap,
        min_segment=cfg.min_segment,
    )
    check_record(record, cfg.u_min, cfg.u_max)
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
        nominal = nominal_plant(fit, record, cfg.u_min, cfg.u_max)
        ranges = uncertainty.ranges(fit)
        PlantRandomization.from_config(ranges, nominal)
        point = operating_point(fit, record)
    except (TypeError, ValueError) as error:
        raise DataError(str(error)) from None
    setpoints = _setpoints(cfg, fit, record)
    out = Path(cfg.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    config = plant_config(nominal, ranges, out / REPORT_FILE, point)
    written = write_plant(
        out,
        plant_yaml(fit, record, config, uncertainty),
        setpoint_yaml(*setpoints, point),
        structure_yaml(*setpoints, cfg.mismatch_filter, cfg.trim_band),
    )
    path = written[0]
    report = _report(cfg, record, fit, nominal, ranges, uncertainty, started)
    report["operating_point"] = point.as_dict()  # the record's u, y, their names and units
    report["setpoints"] = {"low": setpoints[0], "high": setpoints[1]}
    (out / REPORT_FILE).write_text(json.dumps(report, indent=2) + "\n")
    matplotlib.use("Agg")
    from procrl.identification.figure import fit_figure  # matplotlib's backend chosen first

    fit_figure(record, fit).savefig(out / FIGURE_FILE, dpi=110)
    report["files"] = [str(p) for p in (*written, out / REPORT_FILE, out / FIGURE_FILE)]
    report["plant_file"] = str(path)
    return report


def _setpoints(cfg: DictConfig, fit, record) -> tuple[float, float]:
    """The set-points to train for [y unit]: ``setpoint.low/high`` where given, else the
    PV's range in the record widened (:func:`default_setpoints`)."""
    low, high = default_setpoints(fit, record, cfg.u_min, cfg.u_max)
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


def _report(cfg, record, fit, nominal, ranges, uncertainty, started) -> dict:
    gain, dead_time, time_constant = fit_fopdt(nominal)
    simc = simc_from_fopdt(gain, dead_time, time_constant, nominal)
    return {
        "procrl": version("procrl"),
        "data": record.summary(),
        "u_limits": [float(cfg.u_min), float(cfg.u_max)],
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


def train_command(plant_file: Path) -> str:
    """The ``procrl.train`` line that trains on the identified plant, from any folder:
    the plant file by its absolute path (its set-points and structure lie beside it)."""
    return shlex.join(["python", "-m", "procrl.train", f"plant={plant_file}"])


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
    print(train_command(Path(report["plant_file"])))


def cli() -> None:
    """``python -m procrl.identify``: procrl's own message for a mistyped key, then hydra."""
    check_overrides(PROG, "identify", sys.argv[1:])
    main()
