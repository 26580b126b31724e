"""A trained controller against the tuned PI, the SIMC PI and the model-based optimum, on
one protocol."""

from __future__ import annotations

import copy
import json
from dataclasses import asdict
from pathlib import Path

from tensordict import TensorDictBase

from procrl.baselines.decentralised import pi_record
from procrl.baselines.mpc import RecedingHorizon
from procrl.baselines.optimum import OptimalController
from procrl.baselines.pi import PIController, recorded_gains
from procrl.baselines.reference import OPTIMUM, PI, RL, rollout_controllers
from procrl.baselines.simc import SIMC, simc_pi
from procrl.files import (
    BEST_FILE,
    COMPARISON_DIR,
    REPORT_FIGURE_FILE,
    REPORT_METRICS_FILE,
    REPORT_TABLE_FILE,
)
from procrl.plant.env import make_protocol_env
from procrl.plant.metrics import episode_metrics, evaluate_policy, summarize
from procrl.plant.protocol import TEST, Protocol
from procrl.plant.spec import PlantSpec
from procrl.plotting import tracking_figure
from procrl.reports.outside import Outside
from procrl.rl.controller import Controller
from procrl.rl.evaluation import controller_policy
from procrl_runtime import OperatingPoint

COLUMNS = ("return", "iae", "tv", "ss_err", "overshoot", "settling_time")
# each reference's gap in a report, and its column's title
# a fine-tune's (train init=<run>) references beside them: the controller it started
# from, as deployed (its own internal model), and the PI that run tuned, its gains kept
DEPLOYED, DEPLOYED_PI = "procrl (deployed)", "PI (deployed gains)"
GAPS = {
    OPTIMUM: "gap_to_optimum_pct",
    PI: "gap_to_pi_pct",
    SIMC: "gap_to_simc_pct",
    DEPLOYED_PI: "gap_to_deployed_pi_pct",
}
GAP_TITLES = {
    "gap_to_optimum_pct": "gap to optimum",
    "gap_to_pi_pct": "gap to PI",
    "gap_to_simc_pct": "gap to SIMC",
    "gap_to_deployed_pi_pct": "gap to deployed PI",
}


def gap_percent(value: float, reference: float) -> float:
    """How much worse return ``value`` is than ``reference`` [% of ``|reference|``]."""
    return 100.0 * (reference - value) / abs(reference)


def compare(
    controller: Controller | Outside,
    plant: PlantSpec,
    protocol: Protocol,
    *,
    pi: PIController | None = None,
    simc: PIController | None = None,
    others: dict[str, Controller | PIController] | None = None,
    optimum_horizon: int | None = 30,
    progress: bool = False,
) -> tuple[dict, dict[str, TensorDictBase]]:
    """Run ``controller`` (and the tuned PI, the SIMC PI, the ``others`` by label and the
    optimum, where given) on ``protocol`` with ``plant``; ``progress``: a bar of the
    optimum's steps on a terminal (a grid has its own bar). A learned controller among
    ``others`` runs in an env of its own window and internal model.

    A controller from outside procrl (:class:`procrl.reports.outside.Outside`) runs one
    copy per episode under its own name, on the memoryless state.

    Returns the report (per-episode and mean figures per controller, gaps to the optimum
    and to each PI in percent of their returns, ``judged``: the label of ``controller``)
    and the rollouts by controller label.
    """
    episodes = len(protocol.setpoints)
    if isinstance(controller, Outside):  # from outside procrl: one per episode, checked
        label = controller.name
        env = make_protocol_env(plant, protocol, d_y=0, d_a=0)
        copies = [controller.make(episode) for episode in range(episodes)]
        rollouts = {label: rollout_controllers(env, copies)}
    else:
        label = RL
        env = controller_env(controller, plant, protocol)
        rollouts = {RL: evaluate_policy(env, controller_policy(controller), protocol.steps)}
    if pi is not None:
        rollouts[PI] = rollout_controllers(env, [copy.deepcopy(pi) for _ in range(episodes)])
    if simc is not None:
        rollouts[SIMC] = rollout_controllers(env, [copy.deepcopy(simc) for _ in range(episodes)])
    for label, other in (others or {}).items():
        if isinstance(other, Controller):
            own = controller_env(other, plant, protocol)
            rollouts[label] = evaluate_policy(own, controller_policy(other), protocol.steps)
        else:
            rollouts[label] = rollout_controllers(
                env, [copy.deepcopy(other) for _ in range(episodes)]
            )
    if optimum_horizon:
        optima = [make_optimum(plant, protocol.alpha, optimum_horizon) for _ in range(episodes)]
        rollouts[OPTIMUM] = rollout_controllers(env, optima, progress=OPTIMUM if progress else None)
    report: dict = {"protocol": asdict(protocol), "judged": label, "controllers": {}}
    scales = plant_scales(plant)
    for label, rollout in rollouts.items():
        per_episode = episode_metrics(rollout, **scales)
        report["controllers"][label] = {
            "mean": summarize(per_episode),
            "episodes": {k: v.tolist() for k, v in per_episode.items()},
        }
    means = {label: c["mean"]["return"] for label, c in report["controllers"].items()}
    for reference, key in GAPS.items():
        if reference in means:
            report[key] = {label: gap_percent(r, means[reference]) for label, r in means.items()}
    return report, rollouts


def controller_env(controller: Controller, plant: PlantSpec, protocol: Protocol):
    """The protocol's env on ``plant`` with ``controller``'s window and internal model."""
    return make_protocol_env(
        plant,
        protocol,
        d_y=controller.d_y,
        d_a=controller.d_a,
        padding=controller.spec.window_padding,
        model=controller.model,
    )


def simc_of(plant: object) -> PIController | None:
    """The SIMC PI of ``plant``'s FOPDT fit (:func:`procrl.baselines.simc.simc_pi`), or
    None where the rule has no FOPDT to work from (several loops, an ODE, an unstable or
    integrating plant)."""
    if not isinstance(plant, PlantSpec):
        return None
    try:
        return simc_pi(plant)
    except ValueError:
        return None


def make_optimum(plant: object, alpha, horizon: int):
    """The model-based optimum of ``plant``: :class:`OptimalController` for the SISO
    transfer function, :class:`procrl.baselines.mpc.RecedingHorizon` otherwise."""
    if isinstance(plant, PlantSpec):
        return OptimalController(plant, alpha, horizon)
    return RecedingHorizon(plant, alpha, horizon)


def plant_scales(plant: object) -> dict[str, object]:
    """The reward's scales of ``plant`` as :func:`episode_metrics` takes them (none for
    the SISO transfer function: its figures in its own units)."""
    return {"y_scale": getattr(plant, "y_scale", None), "u_scale": getattr(plant, "u_scale", None)}


def markdown_table(report: dict) -> str:
    """The mean figures of every controller, with the gaps, as a markdown table."""
    header = ["controller", "return", "IAE", "TV", "ss err", "overshoot", "settling [samples]"]
    gaps = [k for k in GAP_TITLES if k in report]
    header += [GAP_TITLES[k] for k in gaps]
    rows = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for label, figures in report["controllers"].items():
        mean = figures["mean"]
        cells = [label, *(f"{mean[c]:.{3 if c == 'ss_err' else 2}f}" for c in COLUMNS)]
        cells += [f"{report[k][label]:+.1f} %" for k in gaps]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def write_report(
    report: dict,
    rollouts: dict,
    directory: Path,
    *,
    dt: float,
    plant: object = None,
    operating_point: OperatingPoint | None = None,
) -> list[Path]:
    """The report's figures, table and tracking figure (its protocol's figure episodes,
    in the plant's units where it has an ``operating_point``) in ``directory``; returns
    the paths."""
    directory.mkdir(parents=True, exist_ok=True)
    metrics, table, figure_path = (
        directory / n for n in (REPORT_METRICS_FILE, REPORT_TABLE_FILE, REPORT_FIGURE_FILE)
    )
    episodes = report["protocol"]["figure_episodes"]
    metrics.write_text(json.dumps(report, indent=2))
    table.write_text(markdown_table(report) + "\n")
    name = report["protocol"]["name"]
    names = {k: getattr(plant, k, None) for k in ("y_names", "u_names")}
    figure = tracking_figure(
        rollouts,
        episodes,
        dt=dt,
        title=f"protocol '{name}'",
        operating_point=operating_point,
        **names,
    )
    figure.savefig(figure_path, dpi=120)
    return [metrics, table, figure_path]


def judge_run(
    controller: Controller,
    plant: PlantSpec,
    pi: PIController,
    run_dir: Path,
    protocol: Protocol = TEST,
    *,
    deployed: Path | None = None,
) -> dict:
    """The end of a training run (``train.baselines``): its shipped ``controller`` against
    ``pi`` (the PI the run tuned on its plant), the SIMC PI of the plant's FOPDT fit and
    the optimum on the run's test protocol (the public test of the paper plant); for a
    fine-tune, also against the ``deployed`` run it started from (:func:`deployed_references`).
    Writes the report (:func:`write_report`) in the run's ``comparison/`` folder and
    returns the mean figures, the gaps and the PIs' gains."""
    simc = simc_of(plant)
    others = deployed_references(deployed, plant) if deployed is not None else {}
    report, rollouts = compare(controller, plant, protocol, pi=pi, simc=simc, others=others)
    write_report(
        report,
        rollouts,
        run_dir / COMPARISON_DIR,
        dt=plant.period,
        plant=plant,
        operating_point=controller.operating_point,
    )
    return {
        "mean": {label: c["mean"] for label, c in report["controllers"].items()},
        "gap_to_optimum_pct": report["gap_to_optimum_pct"],
        "gap_to_pi_pct": report["gap_to_pi_pct"],
        **{k: report[k] for k in ("gap_to_simc_pct", "gap_to_deployed_pi_pct") if k in report},
        "pi_gains": pi_record(pi),
        **({"simc_gains": {"kp": simc.kp, "ki": simc.ki}} if simc is not None else {}),
    }


def deployed_references(run: Path, plant: PlantSpec) -> dict[str, Controller | PIController]:
    """What a fine-tune on ``plant`` (the re-identified model) is judged against beside
    the PIs tuned on it: the shipped controller of the ``run`` it started from, with the
    internal model it was deployed with, and the PI that run tuned (its gains, where its
    ``metrics.json`` records them)."""
    references: dict[str, Controller | PIController] = {
        DEPLOYED: Controller.load(Path(run) / BEST_FILE)
    }
    gains = recorded_gains(Path(run))
    if gains is not None:
        references[DEPLOYED_PI] = PIController(gains["kp"], gains["ki"], plant.u_min, plant.u_max)
    return references
