"""Judge a trained run: ``python -m procrl.evaluate run=<run dir> [overrides]``.

Runs the run's controller, the PI tuned on the training plant and the model-based
optimum on a protocol (the public test by default), and writes ``metrics.json``,
``table.md`` and ``tracking.png`` under ``<run>/evaluation/…``, and the same figure and
table to the run's TensorBoard.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from procrl.baselines import tune_pi
from procrl.comparison import Protocol, compare, markdown_table, tuning_setpoints, write_report
from procrl.controller import Controller
from procrl.files import CONF_DIR
from procrl.logs import RunLogger
from procrl.plant import PlantSpec
from procrl.plotting import tracking_figure

RUN_CONFIG = "config.yaml"  # written by procrl.train into the run dir


class EvaluationError(ValueError):
    """An evaluation request that cannot be carried out (bad run dir, window, plant)."""


def _plant(node: DictConfig) -> PlantSpec:
    try:
        return instantiate(node, _convert_="all")
    except InstantiationException as error:
        raise EvaluationError(str(error.__cause__ or error)) from None


def load_run(run: str) -> tuple[Path, DictConfig | None]:
    """The run directory and its training config (None if it was not saved by hydra)."""
    run_dir = Path(run)
    if not run_dir.is_dir():
        raise EvaluationError(
            f"run={run!r} is not a directory: give the output directory of a procrl.train run "
            "(e.g. run=outputs/2026-12-14/02-30-00)"
        )
    config = run_dir / RUN_CONFIG
    return run_dir, OmegaConf.load(config) if config.is_file() else None


def check_controller_window(cfg: DictConfig, controller: Controller) -> None:
    for name, have in (("d_y", controller.d_y), ("d_a", controller.d_a)):
        asked = cfg.state[name]
        if asked is not None and asked != have:
            raise EvaluationError(
                f"state.{name}={asked} but the controller was trained with {name}={have}: its "
                f"networks read a window of that length; drop the override or use "
                f"state.{name}={have}"
            )


def user_overrode(prefix: str) -> bool:
    """Whether a command-line override touches ``prefix`` (e.g. the plant)."""
    if not HydraConfig.initialized():
        return False
    return any(o.lstrip("+~").startswith(prefix) for o in HydraConfig.get().overrides.task)


def evaluate(cfg: DictConfig) -> dict:
    """Compare the run's controller with the PI and the optimum; write the report."""
    if OmegaConf.is_missing(cfg, "run"):
        raise EvaluationError(
            "run=<run dir> is required: python -m procrl.evaluate run=outputs/<date>/<time>"
        )
    run_dir, run_cfg = load_run(cfg.run)
    try:
        controller = Controller.load(run_dir / cfg.controller)
    except (FileNotFoundError, ValueError) as error:
        raise EvaluationError(str(error)) from None
    check_controller_window(cfg, controller)
    training_plant = _plant(run_cfg.plant) if run_cfg is not None else _plant(cfg.plant)
    plant = _plant(cfg.plant) if user_overrode("plant") or run_cfg is None else training_plant
    if (plant.u_min, plant.u_max) != (controller.dims.u_min, controller.dims.u_max):
        print(
            f"procrl.evaluate: note: the controller was trained for inputs in "
            f"[{controller.dims.u_min}, {controller.dims.u_max}], the plant allows "
            f"[{plant.u_min}, {plant.u_max}]",
            file=sys.stderr,
        )
    protocol = Protocol(**OmegaConf.to_container(cfg.protocol, resolve=True))
    pi = tune_pi(training_plant, tuning_setpoints(run_cfg)) if cfg.baselines.pi else None
    horizon = cfg.baselines.optimum_horizon if cfg.baselines.optimum else None
    report, rollouts = compare(controller, plant, protocol, pi=pi, optimum_horizon=horizon)
    report["run"] = str(run_dir)
    report["plant"] = {"num": list(plant.num), "den": list(plant.den), "delay": plant.delay}
    if pi is not None:
        report["pi_gains"] = {"kp": pi.kp, "ki": pi.ki}
    output_dir = run_dir / "evaluation" / f"{protocol.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    episodes = list(cfg.figure_episodes)
    paths = write_report(report, rollouts, output_dir, episodes=episodes, dt=plant.period)
    (output_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    if (run_dir / "tensorboard").is_dir():
        logger = RunLogger(run_dir)
        step = int(controller.metadata.get("frames", 0))
        logger.text(f"evaluate/{protocol.name}", markdown_table(report))
        figure = tracking_figure(rollouts, episodes, dt=plant.period, title=protocol.name)
        logger.figure(f"evaluate/{protocol.name}", figure, step)
        logger.close()
    report["files"] = [str(p) for p in paths]
    return report


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="evaluate")
def main(cfg: DictConfig) -> None:
    """Hydra entry point of the evaluation."""
    try:
        report = evaluate(cfg)
    except (ValueError, OmegaConfBaseException) as error:
        print(f"procrl.evaluate: {error}", file=sys.stderr)
        sys.exit(2)
    print(markdown_table(report))
    print(f"\nwritten: {', '.join(report['files'])}")


if __name__ == "__main__":
    main()
