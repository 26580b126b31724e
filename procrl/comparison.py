"""A trained controller against the tuned PI and the model-based optimum, on one protocol."""

from __future__ import annotations

import copy
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from omegaconf import DictConfig
from tensordict import TensorDictBase

from procrl.baselines import (
    TRAINING_SETPOINTS,
    OptimalController,
    PIController,
    rollout_controllers,
)
from procrl.controller import Controller
from procrl.envs import EVAL_ALPHA, EVAL_STEPS, TEST_SETPOINTS, make_eval_env
from procrl.evaluation import FIGURE_EPISODES, controller_policy
from procrl.metrics import episode_metrics, evaluate_policy, summarize
from procrl.plant import PlantSpec
from procrl.plotting import tracking_figure

RL, PI, OPTIMUM = "procrl", "PI (tuned)", "optimum (knows the plant)"
COLUMNS = ("return", "iae", "tv", "overshoot", "settling_time")


@dataclass
class Protocol:
    """What the controllers are run on: set-points (or schedules), length, cost, noise."""

    name: str = "test"
    setpoints: Sequence = field(default_factory=lambda: list(TEST_SETPOINTS))
    hold: int = 50  # samples per value when the set-points are schedules
    steps: int = EVAL_STEPS
    alpha: Sequence[float] = field(default_factory=lambda: list(EVAL_ALPHA))
    noise_std: float = 0.0
    disturbance_size: float = 0.0
    disturbance_time: int = 100


def tuning_setpoints(run_cfg: DictConfig | None) -> tuple[float, ...]:
    """The set-points the PI is tuned on: the training range's integers (0…5 for the paper)."""
    if run_cfg is None or "setpoint" not in run_cfg:
        return TRAINING_SETPOINTS
    low, high = float(run_cfg.setpoint.low), float(run_cfg.setpoint.high)
    values = tuple(float(v) for v in range(int(-(-low // 1)), int(high // 1) + 1))
    return values or (low, high)


def gap_percent(value: float, reference: float) -> float:
    """How much worse return ``value`` is than ``reference`` [% of ``|reference|``]."""
    return 100.0 * (reference - value) / abs(reference)


def compare(
    controller: Controller,
    plant: PlantSpec,
    protocol: Protocol,
    *,
    pi: PIController | None = None,
    optimum_horizon: int | None = 30,
) -> tuple[dict, dict[str, TensorDictBase]]:
    """Run ``controller`` (and the PI and the optimum) on ``protocol`` with ``plant``.

    Returns the report (per-episode and mean figures per controller, gaps to the optimum
    and to the PI in percent of their returns) and the rollouts by controller label.
    """
    env = make_eval_env(
        plant,
        protocol.setpoints,
        hold=protocol.hold,
        d_y=controller.d_y,
        d_a=controller.d_a,
        alpha=protocol.alpha,
        max_steps=protocol.steps,
        noise_std=protocol.noise_std,
        disturbance_size=protocol.disturbance_size,
        disturbance_time=protocol.disturbance_time,
    )
    episodes = len(protocol.setpoints)
    rollouts = {RL: evaluate_policy(env, controller_policy(controller), protocol.steps)}
    if pi is not None:
        rollouts[PI] = rollout_controllers(env, [copy.deepcopy(pi) for _ in range(episodes)])
    if optimum_horizon:
        optima = [
            OptimalController(plant, protocol.alpha, optimum_horizon) for _ in range(episodes)
        ]
        rollouts[OPTIMUM] = rollout_controllers(env, optima)
    report: dict = {"protocol": asdict(protocol), "controllers": {}}
    for label, rollout in rollouts.items():
        per_episode = episode_metrics(rollout)
        report["controllers"][label] = {
            "mean": summarize(per_episode),
            "episodes": {k: v.tolist() for k, v in per_episode.items()},
        }
    means = {label: c["mean"]["return"] for label, c in report["controllers"].items()}
    for reference, key in ((OPTIMUM, "gap_to_optimum_pct"), (PI, "gap_to_pi_pct")):
        if reference in means:
            report[key] = {label: gap_percent(r, means[reference]) for label, r in means.items()}
    return report, rollouts


def markdown_table(report: dict) -> str:
    """The mean figures of every controller, with the gaps, as a markdown table."""
    header = ["controller", "return", "IAE", "TV", "overshoot", "settling [samples]"]
    gaps = [k for k in ("gap_to_optimum_pct", "gap_to_pi_pct") if k in report]
    header += [
        {"gap_to_optimum_pct": "gap to optimum", "gap_to_pi_pct": "gap to PI"}[k] for k in gaps
    ]
    rows = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for label, figures in report["controllers"].items():
        mean = figures["mean"]
        cells = [label, *(f"{mean[c]:.2f}" for c in COLUMNS)]
        cells += [f"{report[k][label]:+.1f} %" for k in gaps]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def write_report(
    report: dict, rollouts: dict, directory: Path, *, episodes, dt: float
) -> list[Path]:
    """``metrics.json``, ``table.md`` and ``tracking.png`` in ``directory``; returns the paths."""
    directory.mkdir(parents=True, exist_ok=True)
    metrics, table, figure_path = (
        directory / n for n in ("metrics.json", "table.md", "tracking.png")
    )
    metrics.write_text(json.dumps(report, indent=2))
    table.write_text(markdown_table(report) + "\n")
    name = report["protocol"]["name"]
    figure = tracking_figure(rollouts, episodes, dt=dt, title=f"protocol '{name}'")
    figure.savefig(figure_path, dpi=120)
    return [metrics, table, figure_path]


def compare_run(controller_file: Path, plant: PlantSpec, pi: PIController, directory: Path) -> dict:
    """A saved controller against ``pi`` and the optimum on the public test.

    Writes ``metrics.json``, ``table.md`` and ``tracking.png`` in ``directory`` and
    returns the mean figures and the gaps.
    """
    report, rollouts = compare(Controller.load(controller_file), plant, Protocol(), pi=pi)
    write_report(report, rollouts, directory, episodes=FIGURE_EPISODES, dt=plant.period)
    return {
        "mean": {label: c["mean"] for label, c in report["controllers"].items()},
        "gap_to_optimum_pct": report["gap_to_optimum_pct"],
        "gap_to_pi_pct": report["gap_to_pi_pct"],
        "pi_gains": {"kp": pi.kp, "ki": pi.ki},
    }
