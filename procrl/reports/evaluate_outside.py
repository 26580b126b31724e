"""The evaluation of a controller from outside procrl (``python -m procrl.evaluate
controller=<spec> plant=<plant>``, :mod:`procrl.reports.outside`): the protocols, tables
and figures of a run's evaluation, beside the PI tuned on that plant, its SIMC PI and
the optimum, in a folder of its own (:func:`evaluation_dir`)."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from procrl.baselines.decentralised import tune_decentralised_pi
from procrl.baselines.pi import tune_pi
from procrl.cli import training_config
from procrl.config import build
from procrl.plant.build import make_operating_point, make_plant
from procrl.plant.protocol import TUNING_SETPOINTS, Protocol, tuning_setpoints
from procrl.plant.spec import PlantSpec
from procrl.reports.comparison import compare, simc_of, write_report
from procrl.reports.judging import (
    JudgeError,
    grid_files,
    judge_vector,
    say,
    say_what_runs,
    siso_record,
)
from procrl.reports.outside import PI_PREFIX, OutsideControllerError, outside_controller
from procrl.reports.plant_units import UnitsError, grid_in_deviations, in_deviations
from procrl.reports.robustness import RobustnessGrid, run_grid

OUTSIDE_DIR = "outputs/evaluate"  # the evaluations of controllers from outside procrl


class OutsideEvaluationError(ValueError):
    """An evaluation of a controller from outside procrl that cannot be carried out."""


def evaluation_dir(run: str | None, controller: str | None) -> str:
    """Where an evaluation's folders lie: the run's ``evaluation/``, or for a controller
    from outside procrl ``outputs/evaluate/<its name>``."""
    if run is not None:
        return f"{run}/evaluation"
    name = str(controller or "controller").rpartition(":")[2] or "controller"
    if str(controller).startswith(PI_PREFIX):
        name = "pi-" + str(controller).removeprefix(PI_PREFIX)
    name = Path(name).stem if name.endswith(".onnx") else name
    return f"{OUTSIDE_DIR}/" + "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def quoted_controller(args: Sequence[str]) -> list[str]:
    """``args`` with ``controller=pi:kp=0.5,ki=0.1`` quoted for hydra, whose override
    grammar reads ``=`` and ``,`` in a value as syntax (a sweep)."""
    quoted = []
    for arg in args:
        key, _, value = arg.partition("=")
        if key == "controller" and value[:1] not in "'\"" and ("=" in value or "," in value):
            arg = f'controller="{value}"'
        quoted.append(arg)
    return quoted


def evaluate_outside(cfg: DictConfig, output_dir: Path, overrides: Sequence[str] = ()) -> dict:
    """:func:`evaluate` of a controller from outside procrl (``controller=<spec>``) on
    ``plant=``: the same protocols, tables and figures, beside the PI tuned on that plant,
    its SIMC PI and the optimum."""
    grid = "gains" in cfg.protocol
    try:
        fields = OmegaConf.to_container(cfg.protocol, resolve=True)
        protocol = RobustnessGrid(**fields) if grid else Protocol(**fields)
        plant = make_plant(cfg.plant)
        point = None if not isinstance(plant, PlantSpec) else make_operating_point(cfg.plant)
        outside = outside_controller(cfg.controller, plant, point)
        if outside.make(0).operating_point != point:
            raise OutsideEvaluationError(
                f"controller={cfg.controller} speaks the units of the plant it was trained on, "
                "not this one's: judge it from its run directory (run=<run dir>)"
            )
        if point is not None:  # the plant's units: the protocol in its model's deviations
            training = training_config(*_chosen(overrides))
            if grid:
                protocol, cell_test, _ = grid_in_deviations(protocol, point, training, plant)
            else:
                protocol = in_deviations(protocol, point, training, plant)
    except (OutsideControllerError, UnitsError) as error:
        raise OutsideEvaluationError(str(error)) from None
    if not isinstance(plant, PlantSpec):
        return _evaluate_vector(cfg, outside, plant, protocol, output_dir, overrides)
    pi = None
    if cfg.baselines.pi:
        say("tuning the PI on the plant given")
        tuning = TUNING_SETPOINTS
        if point is not None:  # on the set-points of its training config, in deviations
            low, high = (float(training.setpoint[k]) - point.y for k in ("low", "high"))
            tuning = tuning_setpoints(low, high)
        pi = _tuned_pi(plant, tuning)
    simc = simc_of(plant) if cfg.baselines.simc else None
    horizon = cfg.baselines.optimum_horizon if cfg.baselines.optimum else None
    output_dir.mkdir(parents=True, exist_ok=True)
    say_what_runs(protocol, pi is not None, horizon, simc is not None, outside.name)
    references = {"pi": pi, "simc": simc, "optimum_horizon": horizon}
    try:
        if grid:
            test = {} if point is None else {"test": cell_test}
            result = run_grid(outside, plant, protocol, **references, **test)
        else:
            report, rollouts = compare(outside, plant, protocol, **references, progress=True)
    except OutsideControllerError as error:
        raise OutsideEvaluationError(str(error)) from None
    if grid:
        return grid_files({**result, "controller": outside.record()}, output_dir)
    report.update(controller=outside.record(), **siso_record(plant, pi, simc, point))
    paths = write_report(report, rollouts, output_dir, dt=plant.period, operating_point=point)
    report["files"] = [str(p) for p in paths]
    return report


# the PI tuned on a plant and set-points, kept for the process: a sweep of controllers
# (-m controller=a,b) or a script judging several on one plant tunes it once
_TUNED: dict[str, object] = {}


def _tuned_pi(plant, setpoints: Sequence):
    """The PI tuned on ``plant``'s ``setpoints``, once per process: procrl's
    (:func:`procrl.baselines.pi.tune_pi`) for one loop, one per loop
    (:func:`procrl.baselines.decentralised.tune_decentralised_pi`) for several."""
    key = repr((plant, [np.asarray(s).tolist() for s in setpoints]))
    if key not in _TUNED:
        tune = tune_pi if isinstance(plant, PlantSpec) else tune_decentralised_pi
        _TUNED[key] = tune(plant, setpoints)
    return copy.deepcopy(_TUNED[key])


def _chosen(overrides: Sequence[str]) -> tuple[str, list[str]]:
    """The plant option the command line chose, and where a plant file's options lie
    (``hydra.searchpath``, as ``procrl.cli.plant_file_arguments`` spells a file)."""
    plant = next((o.split("=", 1)[1] for o in overrides if o.startswith("plant=")), "paper")
    return plant, [o for o in overrides if o.startswith("hydra.searchpath=")]


def _evaluate_vector(cfg, outside, plant, protocol, output_dir: Path, overrides) -> dict:
    """:func:`evaluate_outside` on a plant of several loops or an ODE plant
    (:func:`procrl.reports.judging.judge_vector`): the test set-points of its training
    config (``procrl.cli.training_config``: the experiment of its name) and one PI per
    loop tuned on its validation set-points. The controller gets the tracked outputs (not
    the measured ones without a set-point)."""

    def pi_for(validation: Protocol):
        if not cfg.baselines.pi:
            return None
        say("tuning one PI per loop on the plant's validation set-points")
        return _tuned_pi(plant, validation.setpoints)

    record = {
        "controller": outside.record(),
        "plant": OmegaConf.to_container(cfg.plant, resolve=True),
    }
    horizon = cfg.baselines.optimum_horizon if cfg.baselines.optimum else None
    try:
        return judge_vector(
            outside, plant, protocol, build(training_config(*_chosen(overrides)).setpoint),
            output_dir, pi_for=pi_for, horizon=horizon, record=record, label=outside.name,
        )  # fmt: skip
    except (JudgeError, OutsideControllerError) as error:
        raise OutsideEvaluationError(str(error)) from None
