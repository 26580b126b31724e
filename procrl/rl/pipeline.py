"""Builders of a training run: env, networks, loss, optimisers, collector, replay buffer,
evaluator and the shipped actor's weight average, wired from the config.

Only this module and the entry points (``procrl.train``, ``procrl.evaluate``) read the
config tree; every builder they call takes typed arguments.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import torch
from omegaconf import DictConfig
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torchrl.collectors import Collector
from torchrl.data import TensorDictReplayBuffer

from procrl.baselines.decentralised import tune_decentralised_pi
from procrl.baselines.pi import PIController, tune_training_pi
from procrl.config import ConfigError, Settings, build
from procrl.files import source_commit
from procrl.plant.build import (
    check_setpoint_range,
    make_operating_point,
    make_plant,
    make_protocols,
    make_randomization,
    make_structure,
    make_training_env,
    setpoint_range,
    training_setpoints,
    window_inputs,
    window_normalisation,
)
from procrl.plant.disturbances import Disturbances
from procrl.plant.spec import PlantSpec
from procrl.plant.transforms import policy_keys
from procrl.rl.agents import dims_from_env, make_actor, make_critic, noise_module
from procrl.rl.checkpoint import carried_gain, trained_window
from procrl.rl.data import make_collector, make_replay_buffer, reward_scale
from procrl.rl.evaluation import Evaluator
from procrl.rl.losses import Objective, Optimizers, make_optimizers
from procrl_runtime import OperatingPoint

if TYPE_CHECKING:
    from torchrl.envs import EnvBase

    from procrl.rl.networks import Dims, NetworkSpec

log = logging.getLogger(__name__)


@dataclass
class Setup:
    """Everything the training loop needs, built from the config."""

    run_dir: Path
    settings: Settings
    plant: PlantSpec  # the nominal training plant (its family aside)
    setpoints: object  # the training set-point schedule
    objective: Objective
    optimizers: Optimizers
    collector: Collector
    buffer: TensorDictReplayBuffer
    policy: TensorDictSequential  # the actor and its exploration noise
    actor: torch.nn.Module
    evaluator: Evaluator
    d_a: int
    reward_scale: float  # stored rewards' factor: algo.reward_scale or derived (reward_scale)
    average: AveragedModel | None = None  # EMA of the actor: what is evaluated and shipped
    pi: PIController | None = None  # the tuned PI, once tuned (tuned_pi)
    commit: str = field(default_factory=source_commit)  # the source that builds and trains

    def tuned_pi(self) -> PIController:
        """The PI tuned on the training plant's model over the training set-points (the
        warm start's gains, the end-of-run baseline): tuned at most once per run, when
        first needed, and kept in :attr:`pi`."""
        if self.pi is None:
            if isinstance(self.plant, PlantSpec):
                self.pi = tune_training_pi(self.plant, self.setpoints)
            else:  # every loop's gains at once, on the validation set-points
                validation = self.evaluator.validation
                self.pi = tune_decentralised_pi(self.plant, validation.setpoints)
        return self.pi

    @property
    def shipped(self) -> torch.nn.Module:
        """The network evaluated, kept as the controller and saved: the actor, or its
        exponential moving average when ``algo.policy_average > 0``."""
        return self.average.module if self.average is not None else self.actor

    @property
    def greedy_policy(self) -> TensorDictModuleBase:
        if self.average is None:
            return self.policy  # its noise is off under the evaluator's deterministic mode
        return TensorDictModule(
            self.average.module, in_keys=policy_keys(self.d_a), out_keys=["action"]
        )

    def checkpoint_modules(self) -> dict[str, object]:
        """Everything a checkpoint saves and a resume restores, by name."""
        return {
            "loss": self.objective.loss,
            "optim_actor": self.optimizers.actor,
            "optim_critic": self.optimizers.critic,
            "exploration": noise_module(self.policy),
            **({"policy_average": self.average} if self.average is not None else {}),
        }


def setup(cfg: DictConfig, settings: Settings, start_frames: int = 0) -> Setup:
    """Build env, networks, loss, collector and buffer from the checked config.

    ``start_frames``: frames already done (on resume); the collector runs the rest.
    Raises :class:`ConfigError` for a value a builder refuses.
    """
    train, algo = settings.train, settings.algo
    plant = make_plant(cfg.plant)
    point = make_operating_point(cfg.plant)
    setpoints = training_setpoints(build(cfg.setpoint), point)  # in deviations
    if not isinstance(plant, PlantSpec):
        check_setpoint_range(plant, *setpoint_range(setpoints))
    elif hasattr(setpoints, "low"):
        warn_unreachable_setpoints(plant, setpoints.low, setpoints.high, point)
    spec = build(cfg.network)
    model = make_structure(cfg.structure, plant)  # what evaluations choose and ship
    d_a = window_inputs(cfg.state.d_a, plant, model)
    if cfg.get("init") and cfg.state.d_a is None:  # the networks' shape is the trained run's
        d_a = trained_window(Path(cfg.init))
    env = make_training_env(
        cfg,
        settings.env,
        plant,
        setpoints,
        seed=settings.seed,
        padding=spec.window_padding,
        model=make_structure(cfg.structure, plant, training=True),
        d_a=d_a,
    )
    u_start = tuple(plant.u0) if hasattr(plant, "u0") else 0.0  # an ODE starts at u0
    dims = dims_from_env(env, *window_normalisation(plant, setpoints), u_start=u_start)
    if cfg.get("init") and cfg.get("init_gain", True) and spec.actor == "absolute":
        dims = replace(dims, u_gain=carried_gain(Path(cfg.init), plant))
    actor, critic = make_networks(spec, dims, env, plant)
    pi = None
    if cfg.get("warm_start") == "pi" and not cfg.get("init") and not start_frames:
        pi = tune_training_pi(plant, setpoints)  # before the loss copies the actor to its target
        start_from_tuned_pi(actor.module, pi, spec)
    policy = build(cfg.exploration, actor, env, train.total_frames)  # annealed over the run
    objective = build(cfg.algo.loss, actor, critic, env.action_spec_unbatched)
    collector = make_collector(
        env,
        policy,
        frames_per_batch=algo.frames_per_batch,
        # a finished run resumed has no frames left; its collector is never iterated
        total_frames=max(train.total_frames - start_frames, algo.frames_per_batch),
        init_random_frames=max(algo.init_random_frames - start_frames, 0),
    )
    return Setup(
        run_dir=Path(cfg.run_dir),
        settings=settings,
        plant=plant,
        setpoints=setpoints,
        objective=objective,
        optimizers=make_optimizers(objective, lr_actor=algo.lr_actor, lr_critic=algo.lr_critic),
        collector=collector,
        buffer=make_replay_buffer(size=algo.buffer_size, batch_size=algo.batch_size),
        policy=policy,
        actor=actor.module,
        evaluator=make_evaluator(
            settings,
            plant,
            spec,
            dims,
            model,
            setpoints,
            family=validation_family(cfg, plant),
            point=point,
            noise_std=measurement_noise(cfg, settings),
        ),
        d_a=d_a,
        reward_scale=reward_scale(algo.reward_scale, plant, setpoints),
        average=make_policy_average(actor.module, algo.policy_average, warmup=True),
        pi=pi,
    )


def make_networks(
    spec: NetworkSpec, dims: Dims, env: EnvBase, plant: PlantSpec
) -> tuple[TensorDictModule, TensorDictModule]:
    """The actor and the critic of ``spec`` for the env's state and the plant's inputs."""
    check_actor_direction(spec, plant)
    try:
        return make_actor(spec, dims, env), make_critic(spec, dims)
    except ValueError as error:  # an actor output the state or plant cannot feed
        raise ConfigError(str(error)) from None


def make_evaluator(
    settings: Settings,
    plant: PlantSpec,
    spec: NetworkSpec,
    dims: Dims,
    model: object,
    setpoints: object = None,
    family: list[dict] | None = None,
    point: OperatingPoint | None = None,
    noise_std: float = 0.0,
) -> Evaluator:
    """The greedy evaluation on the validation protocol (with the training's noise and
    fixed disturbance) and the public test (the paper's, or one placed in the training
    set-points' range for another kind of plant or one with an operating ``point``)."""
    # the Evaluator keeps the fixed part
    disturbances = Disturbances.from_env(settings.env, getattr(plant, "loads", ()))
    return Evaluator(
        plant,
        disturbances=disturbances,
        spec=spec,
        dims=dims,
        dt=plant.period,
        model=model,
        protocols=make_protocols(plant, setpoints, point),
        family_cells=family,
        operating_point=point,
        noise_std=noise_std,
    )


def measurement_noise(cfg: DictConfig, settings: Settings) -> float:
    """The measurement noise's std the controller is trained with (``env.noise_std``) or
    its plant was identified with (the fit's residual std), whichever is larger."""
    noise = float(settings.env.noise_std)
    report = cfg.plant.get("identification")
    if report:
        # a moved or foreign report: the training noise alone
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
            noise = max(noise, float(json.loads(Path(report).read_text())["residual_std"]))
    return noise


def validation_family(cfg: DictConfig, plant: PlantSpec) -> list[dict] | None:
    """The plants ``train.validate_on=family`` validates on beside the nominal: the
    corners of ``plant.randomize`` (None: validation on the nominal plant alone)."""
    if cfg.train.get("validate_on", "nominal") != "family":
        return None
    family = make_randomization(cfg.plant, plant) if isinstance(plant, PlantSpec) else None
    if family is None:
        raise ConfigError(
            "train.validate_on=family validates on the corners of plant.randomize, and "
            "this plant has no family: set plant.randomize.* or train.validate_on=nominal"
        )
    return family.corners()


def make_policy_average(
    actor: torch.nn.Module, decay: float, *, warmup: bool = False
) -> AveragedModel | None:
    """An exponential moving average of the actor's weights (torch's ``AveragedModel``),
    updated after each actor step; ``decay`` 0 means none.

    DDPG's greedy policy moves a lot from one evaluation to the next (public-test return
    ±2 between evaluations 1000 frames apart); averaging the weights over the last
    ~``1 / (1 - decay)`` updates smooths that. With ``warmup`` the decay after ``n``
    updates is ``min(decay, (1 + n) / (10 + n))`` (as TensorFlow's
    ``ExponentialMovingAverage``), so the early average does not drag the first, poor
    actors along.
    """
    if decay == 0:
        return None

    def average(averaged: list, current: list, updates: torch.Tensor) -> None:
        n = int(updates)
        step_decay = min(decay, (1 + n) / (10 + n)) if warmup else decay
        get_ema_multi_avg_fn(step_decay)(averaged, current, updates)

    return AveragedModel(actor, multi_avg_fn=average)


def start_from_tuned_pi(actor, pi: PIController, spec: NetworkSpec) -> None:
    """Set the velocity actor's first gains to ``pi``, the PI tuned on the training
    plant's model (``warm_start=pi``): the first policy is that PI, and training improves
    on it."""
    if spec.actor != "velocity":
        raise ConfigError("warm_start=pi starts a velocity actor: set network.actor=velocity")
    actor.start_from_pi(pi.kp, pi.ki)
    log.info("warm start: the actor starts at the tuned PI (kp %.4g, ki %.4g)", pi.kp, pi.ki)


def check_actor_direction(spec: NetworkSpec, plant: PlantSpec) -> None:
    """The velocity actor's integral gain is positive: the plant must be direct acting."""
    if spec.actor != "velocity" or not isinstance(plant, PlantSpec):
        return  # the velocity actor refuses several inputs or outputs itself
    gain = plant.steady_state_gain
    if spec.actor == "velocity" and not gain > 0:
        raise ConfigError(
            f"network.actor=velocity integrates e = sp - y with a positive gain, so it needs "
            f"a plant whose steady-state gain is positive (direct acting); plant.num/den "
            f"give {gain:.4g}: use network.actor=absolute for this plant"
        )


def warn_unreachable_setpoints(
    plant: PlantSpec, low: float, high: float, point: OperatingPoint | None = None
) -> None:
    """Warn when a set-point needs a steady-state input beyond the actuator limits
    (``low``, ``high`` in deviations; the message in the plant's units)."""
    gain = plant.steady_state_gain
    if not math.isfinite(gain) or gain == 0:
        return
    reachable = sorted((gain * plant.u_min, gain * plant.u_max))
    if low < reachable[0] - 1e-9 or high > reachable[1] + 1e-9:
        y0, u0 = (point.y, point.u) if point is not None else (0.0, 0.0)
        warnings.warn(
            f"set-points in [{low + y0:g}, {high + y0:g}] but at steady state the plant "
            f"reaches only [{reachable[0] + y0:.4g}, {reachable[1] + y0:.4g}] with u in "
            f"[{plant.u_min + u0:g}, {plant.u_max + u0:g}] (gain {gain:.3g}): those "
            "set-points cannot be tracked without offset",
            stacklevel=2,
        )
