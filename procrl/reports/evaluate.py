"""Judge a trained run: ``python -m procrl.evaluate run=<run dir> [overrides]``.

Runs the run's controller, the PI tuned on the training plant and the model-based
optimum on a protocol (the public test by default, ``procrl.plant.protocol``), and writes the
report (metrics, table, tracking figure) into hydra's folder for the evaluation,
``<run>/evaluation/<protocol>-<time>/`` (``conf/evaluate.yaml``), and the same figure and
table to the run's TensorBoard.

The plant is the run's own. ``plant.<field>=…`` overrides change those fields of it
(e.g. ``plant.num=[0.0625]``: the run's plant with its gain 25 % higher);
``plant=<option>`` evaluates on that config option instead: the overrides hydra records
for the command (``HydraConfig``'s ``overrides.task``) say which, since the composed
``plant`` node alone cannot tell a field given on the command line from the option's
default. The PI keeps the gains tuned on the training plant; the optimum always knows
the plant it controls.

The controller runs in the structure it was trained in; ``structure=internal_model``
(with its ``structure.trim_*`` fields) puts a trained actor inside the internal model of
its training plant instead, ``structure=none`` runs the actor alone.

``controller=<spec>`` without ``run=`` judges a controller from outside procrl
(:mod:`procrl.reports.outside`: a class, an exported ``.onnx``, a PI by its gains) on
``plant=`` the same way, beside the PI tuned on that plant, its SIMC PI and the
optimum, into ``outputs/evaluate/<its name>/<protocol>-<time>/``.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf, open_dict
from omegaconf.errors import OmegaConfBaseException

from procrl.baselines.decentralised import (
    recorded_decentralised_pi,
    tune_decentralised_pi,
)
from procrl.baselines.pi import recorded_gains, run_pi, tune_pi
from procrl.cli import check_overrides
from procrl.config import ConfigError, build, load_run_config
from procrl.files import (
    BEST_FILE,
    CONF_DIR,
    CONFIG_FILE,
    HYDRA_DIR,
    TENSORBOARD_DIR,
    remove_unused_run_dir,
)
from procrl.plant.build import (
    make_plant,
    make_structure,
)
from procrl.plant.protocol import (
    TEST,
    Protocol,
    register_configs,
    tuning_setpoints,
)
from procrl.plant.spec import PlantSpec
from procrl.plotting import tracking_figure
from procrl.reports.comparison import compare, markdown_table, simc_of, write_report
from procrl.reports.evaluate_outside import (
    OutsideEvaluationError,
    evaluate_outside,
    evaluation_dir,
    quoted_controller,
)
from procrl.reports.judging import (
    JudgeError,
    grid_files,
    judge_vector,
    say,
    say_what_runs,
    siso_record,
)
from procrl.reports.plant_units import (
    UnitsError,
    check_units,
    grid_in_deviations,
    in_deviations,
    shift,
)
from procrl.reports.robustness import (
    RobustnessGrid,
    region_grid,
    region_text,
    register_config,
    run_grid,
)
from procrl.rl.controller import Controller
from procrl.rl.logs import RunLogger

register_configs()  # the protocol group, before hydra composes evaluate.yaml
register_config()  # and its robustness option
# a sweep's job folders lie in each run's evaluation/ folder, wherever the sweep is run
OmegaConf.register_new_resolver(
    "procrl.absolute", lambda path: str(Path(path).resolve()), replace=True
)


OmegaConf.register_new_resolver("procrl.evaluation_dir", evaluation_dir, replace=True)


RUN_REQUIRED = (
    "run=<run dir> or controller=<spec> is required: python -m procrl.evaluate "
    "run=outputs/<date>/<time>, or controller=<module>:<Class> plant=<plant>"
)


class EvaluationError(ValueError):
    """An evaluation request that cannot be carried out (bad run dir, plant, protocol)."""


def load_run(run: str) -> tuple[Path, DictConfig | None]:
    """The run directory and its training config (None if there is none)."""
    run_dir = Path(run)
    if not run_dir.is_dir():
        raise EvaluationError(_not_a_directory(run))
    config = run_dir / CONFIG_FILE
    return run_dir, load_run_config(config) if config.is_file() else None


def plant_node(cfg: DictConfig, run_cfg: DictConfig | None, overrides: Sequence[str]) -> DictConfig:
    """The plant to evaluate on: the run's own with the ``plant.<field>`` overrides
    applied, or the ``plant=<option>`` chosen (the composed ``cfg.plant``)."""
    keys, chosen = [], run_cfg is None
    for override in OverridesParser.create().parse_overrides(list(overrides)):
        key = override.key_or_group
        chosen |= key == "plant"
        if key.startswith("plant."):
            keys.append(key)
    if chosen:
        return cfg.plant
    node = run_cfg.plant.copy()
    for key in keys:
        OmegaConf.update(node, key.removeprefix("plant."), OmegaConf.select(cfg, key))
    return node


def _keeping_prediction(node: DictConfig, trained, overrides: Sequence[str]) -> DictConfig:
    """The ``structure`` to evaluate in, with the trained model's ``predict`` unless the
    command line sets it: an actor trained on the prediction reads its window only."""
    named = any(o.lstrip("+~").startswith("structure.predict") for o in overrides)
    if named or trained is None or node.get("kind") != "internal_model":
        return node
    node = node.copy()
    with open_dict(node):
        node.predict = bool(getattr(trained, "predict", False))
    return node


def evaluate(cfg: DictConfig, output_dir: Path, overrides: Sequence[str] = ()) -> dict:
    """Compare the run's controller with the PI and the optimum; write the report into
    ``output_dir`` (hydra's folder for the evaluation).

    ``overrides``: the command line's overrides (they say which ``plant`` fields change).
    """
    if cfg.run is None:
        if cfg.controller is None:
            raise EvaluationError(RUN_REQUIRED)
        return evaluate_outside(cfg, output_dir, overrides)
    run_dir, run_cfg = load_run(cfg.run)
    grid = "gains" in cfg.protocol
    try:
        controller = Controller.load(run_dir / (cfg.controller or BEST_FILE))
        fields = OmegaConf.to_container(cfg.protocol, resolve=True)
        protocol = RobustnessGrid(**fields) if grid else Protocol(**fields)
        training_plant = make_plant(run_cfg.plant) if run_cfg is not None else None
        plant = make_plant(plant_node(cfg, run_cfg, overrides))
        if cfg.get("structure") is not None:  # around the actor, instead of the trained one
            node = _keeping_prediction(cfg.structure, controller.model, overrides)
            controller.model = make_structure(node, training_plant or plant)
    except (FileNotFoundError, ValueError) as error:
        raise EvaluationError(str(error)) from None
    _note_bounds(controller, plant)
    if not isinstance(plant, PlantSpec):
        return _evaluate_vector(cfg, run_dir, run_cfg, controller, plant, protocol, output_dir)
    point, cell_test = controller.operating_point, TEST
    try:
        check_units(point, plant_node(cfg, run_cfg, overrides))
        if point is not None and grid:
            protocol, cell_test, note = grid_in_deviations(protocol, point, run_cfg, plant)
            if note is not None:
                say(note)
        elif point is not None:
            protocol = in_deviations(protocol, point, run_cfg, plant)
    except UnitsError as error:
        raise EvaluationError(str(error)) from None
    pi = None
    if cfg.baselines.pi:
        setpoints = run_cfg.setpoint if run_cfg is not None else {}
        low_high = (setpoints.get("low"), setpoints.get("high"))
        if point is not None and None not in low_high:  # the plant's units: to deviations
            low_high = tuple(v - point.y for v in low_high)
        if training_plant is None:  # a bare controller file: the PI of the plant given
            say("tuning the PI on the plant given")
            pi = tune_pi(plant, tuning_setpoints(*low_high))
        else:  # the one the run recorded, tuned on its training plant
            if recorded_gains(run_dir) is None:
                say("tuning the PI on the run's training plant (the run recorded none)")
            pi = run_pi(run_dir, training_plant, tuning_setpoints(*low_high))
    # the engineer's rule on the same model as the tuned PI: the training plant's FOPDT
    simc = simc_of(training_plant or plant) if cfg.baselines.simc else None
    horizon = cfg.baselines.optimum_horizon if cfg.baselines.optimum else None
    output_dir.mkdir(parents=True, exist_ok=True)
    say_what_runs(protocol, pi is not None, horizon, simc is not None)
    if grid:
        try:
            result = run_grid(
                controller,
                plant,
                protocol,
                pi=pi,
                simc=simc,
                optimum_horizon=horizon,
                test=cell_test,
            )
            ranges = _identified_region(run_cfg)
            if ranges is not None:
                say(f"and on the identified plant's uncertainty region: {region_text(ranges)}")
                region = run_grid(
                    controller,
                    plant,
                    region_grid(ranges),
                    pi=pi,
                    simc=simc,
                    optimum_horizon=horizon,
                    test=cell_test,
                )
                result["identified_region"] = {"ranges": ranges, **region}
        except ValueError as error:
            raise EvaluationError(str(error)) from None
        result["run"] = str(run_dir)
        if point is not None:  # the grid's step_setpoint is in deviations from it
            result["operating_point"] = point.as_dict()
        return grid_files(result, output_dir)
    report, rollouts = compare(
        controller, plant, protocol, pi=pi, simc=simc, optimum_horizon=horizon, progress=True
    )
    report.update(run=str(run_dir), **siso_record(plant, pi, simc, point))
    paths = write_report(report, rollouts, output_dir, dt=plant.period, operating_point=point)
    if (run_dir / TENSORBOARD_DIR).is_dir():
        logger = RunLogger(run_dir)
        step = int(controller.metadata.get("frames", 0))
        logger.text(f"evaluate/{protocol.name}", markdown_table(report))
        episodes = protocol.figure_episodes
        figure = tracking_figure(
            rollouts, episodes, dt=plant.period, title=protocol.name, operating_point=point
        )
        logger.figure(f"evaluate/{protocol.name}", figure, step)
        logger.close()
    report["files"] = [str(p) for p in paths]
    return report


def _identified_region(run_cfg: DictConfig | None) -> dict | None:
    """The ``randomize`` ranges of the identification a run's plant came from
    (``plant.identification``), or None for a typed plant or a file gone missing."""
    path = run_cfg.plant.get("identification") if run_cfg is not None else None
    if not path:
        return None
    try:
        return json.loads(Path(path).read_text())["randomize"]
    except (OSError, ValueError, KeyError) as error:
        say(f"note: no uncertainty region to drift over ({path}: {error})")
        return None


def _evaluate_vector(cfg, run_dir, run_cfg, controller, plant, protocol, output_dir) -> dict:
    """:func:`evaluate` for a plant with several loops or an ODE
    (:func:`procrl.reports.judging.judge_vector`): the run's own test set-points and the
    decentralised PI the run recorded (else tuned on its validation set-points)."""
    if run_cfg is None:
        raise EvaluationError("a controller of this plant is evaluated from its run directory")

    def pi_for(validation: Protocol):
        if not cfg.baselines.pi:
            return None
        pi = recorded_decentralised_pi(run_dir, plant)
        if pi is None:
            say("tuning one PI per loop on the run's validation set-points")
            pi = tune_decentralised_pi(plant, validation.setpoints)
        return pi

    record = {"run": str(run_dir), "plant": OmegaConf.to_container(run_cfg.plant, resolve=True)}
    horizon = cfg.baselines.optimum_horizon if cfg.baselines.optimum else None
    try:
        return judge_vector(
            controller, plant, protocol, build(run_cfg.setpoint), output_dir,
            pi_for=pi_for, horizon=horizon, record=record,
        )  # fmt: skip
    except JudgeError as error:
        raise EvaluationError(str(error)) from None


def _note_bounds(controller: Controller, plant: PlantSpec) -> None:
    def bounds(low, high) -> list[list[float]]:  # a number, or one per input
        return [np.atleast_1d(np.asarray(v, dtype=float)).tolist() for v in (low, high)]

    if bounds(plant.u_min, plant.u_max) != bounds(controller.dims.u_min, controller.dims.u_max):
        u0 = controller.operating_point.u if controller.operating_point is not None else 0.0
        print(  # in the plant's units, as the user gave them
            f"procrl.evaluate: note: the controller was trained for inputs in "
            f"[{shift(controller.dims.u_min, u0)}, {shift(controller.dims.u_max, u0)}], "
            f"the plant allows [{shift(plant.u_min, u0)}, {shift(plant.u_max, u0)}]",
            file=sys.stderr,
        )


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="evaluate")
def main(cfg: DictConfig) -> None:
    """Hydra entry point of the evaluation."""
    hydra_cfg = HydraConfig.get()
    output_dir = Path(hydra_cfg.runtime.output_dir)
    try:
        # a plant file's folder too (procrl.cli.plant_file_arguments: a hydra.searchpath)
        found = [o for o in hydra_cfg.overrides.hydra if o.startswith("hydra.searchpath=")]
        report = evaluate(cfg, output_dir, [*hydra_cfg.overrides.task, *found])
    except (EvaluationError, OutsideEvaluationError, ConfigError, OmegaConfBaseException) as error:
        remove_unused_run_dir(output_dir, {HYDRA_DIR})  # hydra's record alone
        print(f"procrl.evaluate: {error}", file=sys.stderr)
        sys.exit(2)
    print(report["table"] if "table" in report else markdown_table(report))
    print(f"\nwritten: {', '.join(report['files'])}")


def cli() -> None:
    """``python -m procrl.evaluate``: procrl's own message for a mistyped key or a missing
    ``run=`` (hydra's folder for the evaluation lies in the run), then hydra."""
    args = quoted_controller(sys.argv[1:])
    sys.argv[1:] = args
    check_overrides("procrl.evaluate", "evaluate", args)
    problem = _run_problem(args)
    if problem is not None:
        print(f"procrl.evaluate: {problem}", file=sys.stderr)
        sys.exit(2)
    main()


def _run_problem(args: Sequence[str]) -> str | None:
    """What is wrong with the ``run=`` argument, checked before hydra makes its folder for
    the evaluation inside it; None when it names directories (or hydra's help is asked),
    or when a controller from outside procrl is given instead."""
    if any(a.startswith("--help") or a.startswith("--hydra-help") for a in args):
        return None
    runs = [a.removeprefix("run=") for a in args if a.startswith("run=")]
    if not runs:
        return None if any(a.startswith("controller=") for a in args) else RUN_REQUIRED
    for run in runs[-1].split(","):  # a sweep's runs: -m run=a,b
        if not Path(run).is_dir():
            return _not_a_directory(run)
    return None


def _not_a_directory(run: str) -> str:
    return (
        f"run={run!r} is not a directory: give the output directory of a procrl.train run "
        "(e.g. run=outputs/2026-12-14/02-30-00)"
    )
