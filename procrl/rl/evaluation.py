"""Greedy evaluation during and after training on the validation and test protocols."""

from __future__ import annotations

import copy
from dataclasses import replace

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn

from procrl.plant.disturbances import NO_DISTURBANCES, Disturbances
from procrl.plant.env import make_protocol_env
from procrl.plant.family import PlantCells
from procrl.plant.metrics import episode_metrics, evaluate_policy, summarize
from procrl.plant.protocol import TEST, VALIDATION, Protocol
from procrl.plant.spec import PlantSpec
from procrl.plant.transforms import policy_keys
from procrl.plotting import tracking_figure
from procrl.rl.controller import Controller
from procrl.rl.logs import RunLogger
from procrl.rl.networks import Dims, NetworkSpec
from procrl_runtime import InternalModel, OperatingPoint

FAMILY_VALIDATION = "validation_family"  # the validation episodes on the family's corners


class Evaluator:
    """Scores a policy on the validation protocol (model selection) and the public test.

    Validation uses the training distribution (integer set-points 1…5 for the paper
    plant; ``protocols`` gives another plant's, placed in its set-point range) so that
    picking the best controller never looks at the test's set-points. It sees the
    training's measurement noise and fixed steps (``disturbances.fixed``; the random
    per-episode steps are for training only); the public test never does. Without them,
    the two protocols differ only in their set-points and run as one batched rollout of
    13 plant copies: one rollout's Python overhead instead of two (0.26–0.33 s against
    0.47–0.63 s an evaluation here, ``benchmarks/evaluation_cost.py``;
    a default run makes 41).

    With ``family_cells`` (``train.validate_on=family``) the validation set-points also
    run on each of those plants (the corners of ``plant.randomize``), and the validation
    return that chooses the shipped controller is the mean over them and the nominal.
    """

    def __init__(
        self,
        plant: PlantSpec,
        *,
        disturbances: Disturbances = NO_DISTURBANCES,
        spec: NetworkSpec,
        dims: Dims,
        dt: float,
        model: InternalModel | None = None,
        protocols: tuple[Protocol, Protocol] = (VALIDATION, TEST),
        family_cells: list[dict] | None = None,
        operating_point: OperatingPoint | None = None,
        noise_std: float = 0.0,
    ) -> None:
        self.operating_point = operating_point  # the shipped controller's units
        self.noise_std = noise_std  # the measurement noise trained or identified with
        windows = dict(d_y=dims.window - 1, d_a=dims.d_a, padding=spec.window_padding, model=model)
        base_validation, test = protocols
        validation = replace(
            base_validation,
            noise_std=disturbances.noise_std,
            disturbance_size=disturbances.output_step,
            disturbance_time=disturbances.output_step_time,
            input_disturbance_size=disturbances.input_step,
            input_disturbance_time=disturbances.input_step_time,
        )
        if disturbances.fixed.none:  # no noise, no step: validation and test run as one
            n = len(base_validation.setpoints)
            both = replace(test, setpoints=[*base_validation.setpoints, *test.setpoints])
            self.protocol_envs = [
                (
                    make_protocol_env(plant, both, **windows),
                    {"validation": slice(0, n), "test": slice(n, None)},
                )
            ]
        else:
            self.protocol_envs = [
                (make_protocol_env(plant, validation, **windows), {"validation": slice(None)}),
                (make_protocol_env(plant, test, **windows), {"test": slice(None)}),
            ]
        if family_cells:  # the validation set-points again on every given plant
            points = list(validation.setpoints)
            cells = [cell for cell in family_cells for _ in points]
            on_cells = replace(validation, setpoints=points * len(family_cells))
            env = make_protocol_env(plant, on_cells, **windows, plants=PlantCells(cells=cells))
            self.protocol_envs.append((env, {FAMILY_VALIDATION: slice(None)}))
        self.spec, self.dims, self.dt, self.model = spec, dims, dt, model
        self.validation, self.test = base_validation, test
        self.scales = {
            "y_scale": getattr(plant, "y_scale", None),
            "u_scale": getattr(plant, "u_scale", None),
        }
        self.names = {"y_names": _names(plant, "y_names"), "u_names": _names(plant, "u_names")}

    def evaluate(self, policy: TensorDictModuleBase) -> tuple[dict, dict]:
        """``({"validation": means, "test": means, "test_episodes": lists}, rollouts)``."""
        rollouts = {}
        for env, protocols in self.protocol_envs:
            rollout = evaluate_policy(env, policy, self.test.steps)
            rollouts.update({name: rollout[rows] for name, rows in protocols.items()})
        per_episode = {name: episode_metrics(r, **self.scales) for name, r in rollouts.items()}
        family = per_episode.pop(FAMILY_VALIDATION, None)
        report = {}
        if family is not None:  # the choice over the nominal plant and the family's corners
            report["validation_nominal"] = summarize(per_episode["validation"])
            nominal = per_episode["validation"]
            per_episode["validation"] = {k: torch.cat([v, family[k]]) for k, v in nominal.items()}
        report.update({name: summarize(per_episode[name]) for name in ("validation", "test")})
        report["test_episodes"] = {k: v.tolist() for k, v in per_episode["test"].items()}
        return report, rollouts

    def run(
        self, policy: TensorDictModuleBase, logger: RunLogger, frames: int, *, figure: bool = True
    ) -> dict:
        """Evaluate, log ``eval/…`` (validation) and ``eval/test_…`` scalars and the figure."""
        report, rollouts = self.evaluate(policy)
        scalars = {f"eval/{k}": v for k, v in report["validation"].items()}
        scalars.update({f"eval/test_{k}": v for k, v in report["test"].items()})
        logger.scalars(scalars, frames)
        if figure:
            title = f"greedy policy after {frames} frames (test set-points)"
            plot = tracking_figure(
                {"procrl": rollouts["test"]},
                self.test.figure_episodes,
                dt=self.dt,
                title=title,
                operating_point=self.operating_point,
                **self.names,
            )
            logger.figure("eval/tracking", plot, frames)
        return report

    def controller(self, actor: nn.Module, frames: int, report: dict) -> Controller:
        """A frozen copy of ``actor`` as a :class:`Controller` with its scores attached."""
        metadata = {
            "frames": frames,
            "validation_return": report["validation"]["return"],
            "test_return": report["test"]["return"],
            "noise_std": self.noise_std,  # what the drift monitor's threshold reads
        }
        model = copy.deepcopy(self.model)
        return Controller(
            copy.deepcopy(actor), self.spec, self.dims, metadata, model, self.operating_point
        )

    def report(self, controller: Controller) -> dict:
        """The report of a saved controller, run through the same envs."""
        return self.evaluate(controller_policy(controller))[0]


def controller_policy(controller: Controller) -> TensorDictModule:
    """A saved controller's actor reading the env's state keys, for ``env.rollout``."""
    return TensorDictModule(
        controller.actor, in_keys=policy_keys(controller.d_a), out_keys=["action"]
    )


def _names(plant: object, name: str) -> tuple[str, ...] | None:
    """The plant's output or input labels (None: a SISO plant's ``y`` and ``u``)."""
    return getattr(plant, name, None)
