"""``python -m procrl.identify data=<csv> u_min=… u_max=…``: the record checked, the
model fitted (:mod:`procrl.identification.fit`), and ``out/`` written: the plant option
``plant/identified.yaml``, ``identification.json`` and ``fit.png``; then the one line that
trains on it. Bad data is refused before anything is written: exit 2, one line.
"""

from __future__ import annotations

import json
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
    PLANT_OPTION,
    Uncertainty,
    nominal_plant,
    plant_config,
    plant_yaml,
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
    record = read_csv(cfg.data, time=cfg.time, u=cfg.u, y=cfg.y, dt=cfg.dt)
    check_record(record, cfg.u_min, cfg.u_max)
    fit = identify(
        record,
        kind=cfg.model,
        validation_fraction=cfg.validation_fraction,
        max_dead_time=cfg.max_dead_time,
    )
    if fit.model.gain < 0:
        raise DataError(
            f"data={record.source}: the process is reverse acting (gain {fit.model.gain:.4g}); "
            "procrl's baselines take direct-acting processes: record u with its sign flipped "
            "(and u_min, u_max as -u_max, -u_min)"
        )
    try:
        uncertainty = Uncertainty(**OmegaConf.to_container(cfg.uncertainty))
        nominal = nominal_plant(fit, record, cfg.u_min, cfg.u_max)
        ranges = uncertainty.ranges(fit)
        PlantRandomization.from_config(ranges, nominal)
    except (TypeError, ValueError) as error:
        raise DataError(str(error)) from None
    out = Path(cfg.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    config = plant_config(nominal, ranges, out / REPORT_FILE)
    path = write_plant(out, plant_yaml(fit, record, config, uncertainty))
    report = _report(cfg, record, fit, nominal, ranges, uncertainty, started)
    (out / REPORT_FILE).write_text(json.dumps(report, indent=2) + "\n")
    matplotlib.use("Agg")
    from procrl.identification.figure import fit_figure  # matplotlib's backend chosen first

    fit_figure(record, fit).savefig(out / FIGURE_FILE, dpi=110)
    report["files"] = [str(path), str(out / REPORT_FILE), str(out / FIGURE_FILE)]
    return report


def _report(cfg, record, fit, nominal, ranges, uncertainty, started) -> dict:
    gain, dead_time, time_constant = fit_fopdt(nominal)
    simc = simc_from_fopdt(gain, dead_time, time_constant, nominal)
    return {
        "procrl": version("procrl"),
        "data": record.summary(),
        "operating_point": {"u": record.u0, "y": fit.y0},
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


def train_command(out: Path, cfg: DictConfig) -> str:
    """The ``procrl.train`` line that trains on the identified plant, from any folder."""
    words = [
        "python",
        "-m",
        "procrl.train",
        f"hydra.searchpath=[file://{out}]",
        f"plant={PLANT_OPTION}",
        f"structure.mismatch_filter={cfg.mismatch_filter:g}",
        "structure.training_mismatch_filter=0",
    ]
    words += [
        f"setpoint.{k}={cfg.setpoint[k]}" for k in ("low", "high") if cfg.setpoint[k] is not None
    ]
    return shlex.join(words)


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
    print(
        f"  K = {values['gain']:.4g} ± {std['gain']:.2g}, τ = {values['time_constant']:.4g} ± "
        f"{std['time_constant']:.2g}, θ = {values['dead_time']:.4g} ± {std['dead_time']:.2g}; "
        f"SIMC PI kp {report['simc_pi']['kp']:.4g}, ki {report['simc_pi']['ki']:.4g}"
    )
    for path in report["files"]:
        print(f"  written: {path}")
    print(train_command(Path(cfg.out).resolve(), cfg))


def cli() -> None:
    """``python -m procrl.identify``: procrl's own message for a mistyped key, then hydra."""
    check_overrides(PROG, "identify", sys.argv[1:])
    main()
