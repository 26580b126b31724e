"""Builders of the transformed environments for training and for evaluation."""

from __future__ import annotations

from collections.abc import Sequence

from torchrl.envs import Compose, InitTracker, RewardSum, StepCounter, TransformedEnv

from procrl.plant.disturbances import NO_DISTURBANCES, Disturbances
from procrl.plant.family import PlantRandomization
from procrl.plant.lti import LTIPlant, PlantSpec
from procrl.plant.mimo import TransferMatrix
from procrl.plant.ode import ODEPlant, ODESpec
from procrl.plant.process import ProcessEnv
from procrl.plant.protocol import EVAL_ALPHA, EVAL_STEPS, TEST_SETPOINTS, Protocol
from procrl.plant.setpoints import (
    FixedSetpoints,
    SetpointSchedule,
    SetpointSequences,
    episode_schedules,
)
from procrl.plant.transforms import make_state_transforms
from procrl_runtime import InternalModel


def make_env(
    plant: PlantSpec | TransferMatrix | ODESpec,
    setpoints: SetpointSchedule,
    *,
    num_envs: int = 1,
    d_y: int = 2,
    d_a: int = 2,
    alpha: Sequence[float] = EVAL_ALPHA,
    max_steps: int = 200,
    disturbances: Disturbances = NO_DISTURBANCES,
    randomize: PlantRandomization | None = None,
    seed: int | None = None,
    padding: str = "same",
    model: InternalModel | None = None,
    privileged: bool = False,
) -> TransformedEnv:
    """The plant of batch ``[num_envs]`` with the eq. 9 state, the eq. 13 reward and a time limit.

    Parameters
    ----------
    plant : PlantSpec, TransferMatrix or ODESpec
        The process and its actuator limits (``make_process`` picks its env).
    setpoints : SetpointSchedule
        What each copy tracks; drawn anew at each reset.
    num_envs : int >= 1
        Plant copies stepped together.
    d_y, d_a : int >= 0
        Window lengths of eq. 9.
    alpha : list of float
        Diagonal of ``Q`` for the input-increment penalty (``[]``: ``Q = 0``).
    max_steps : int >= 1
        Episode length ``T`` [samples]; episodes are truncated there, never terminated.
    disturbances : Disturbances
        Measurement noise, fixed steps on the output and the applied input, and random
        per-episode steps (:class:`procrl.plant.disturbances.Disturbances`).
    randomize : PlantRandomization or None
        A family of plants around ``plant``, one drawn per copy at every reset.
    seed : int or None
        Seed of the env's generator (set-points, noise, drawn plants).
    padding : {"same", "rest"}
        The window before the start (``NetworkSpec.window_padding`` of the controller).
    model : InternalModel or None
        The internal-model structure around the actor (``procrl.plant.structure``), or none.
    privileged : bool
        Also observe each copy's drawn plant and unmeasured loads (``plant_parameters``,
        :class:`procrl.plant.process.ProcessEnv`), for a critic that sees them.
    """
    # num_envs and max_steps are checked where the config is read (procrl.config.
    # EnvSettings), the window and alpha by make_state_transforms.
    state = make_state_transforms(  # validates before the plant
        d_y,
        d_a,
        alpha,
        padding,
        model,
        u_scale=getattr(plant, "u_scale", None),
        aux=getattr(plant, "n_aux", 0) > 0,
    )
    base = make_process(
        plant,
        setpoints,
        horizon=max_steps,
        batch_size=[num_envs],
        disturbances=disturbances,
        randomize=randomize,
        seed=seed,
        **({"privileged": True} if privileged else {}),
    )
    return TransformedEnv(
        base,
        Compose(*state, StepCounter(max_steps=max_steps), InitTracker(), RewardSum()),
    )


def make_process(
    plant: PlantSpec | TransferMatrix | ODESpec,
    setpoints: SetpointSchedule,
    *,
    randomize: PlantRandomization | None = None,
    **options,
) -> ProcessEnv:
    """The batched process env of a plant spec: :class:`LTIPlant` for a transfer function
    or matrix, :class:`procrl.plant.ode.ODEPlant` for an ODE (``options``: horizon,
    batch_size, disturbances, seed)."""
    if randomize is not None and not isinstance(plant, PlantSpec):
        raise ValueError(
            "plant.randomize draws a family of SISO transfer functions; this plant is "
            f"a {type(plant).__name__}: leave plant.randomize unset"
        )
    if options.get("privileged") and not isinstance(plant, PlantSpec):
        raise ValueError(
            "network.critic_sees_plant shows the critic each copy's drawn transfer "
            f"function; this plant is a {type(plant).__name__}: set network.critic_sees_plant=false"
        )
    if isinstance(plant, ODESpec):
        return ODEPlant(plant, setpoints, **options)
    return LTIPlant(plant, setpoints, randomize=randomize, **options)


def make_eval_env(
    plant: PlantSpec,
    setpoint_values: Sequence[float] | Sequence[Sequence[float]] = TEST_SETPOINTS,
    *,
    hold: int = 50,
    d_y: int = 2,
    d_a: int = 2,
    alpha: Sequence[float] = EVAL_ALPHA,
    max_steps: int = EVAL_STEPS,
    disturbances: Disturbances = NO_DISTURBANCES,
    seed: int = 0,
    padding: str = "same",
    model: InternalModel | None = None,
    plants: PlantRandomization | None = None,
) -> TransformedEnv:
    """One plant copy per set-point, from rest, scored with the protocol's fixed ``alpha``.

    ``setpoint_values`` holds one number per copy (a constant set-point), or one sequence
    per copy (a change schedule, each value held ``hold`` samples). ``plants``: the
    copies' own plants around ``plant`` (a :class:`procrl.plant.family.PlantCells`);
    None: every copy on ``plant``.
    """
    schedules, changing = episode_schedules(setpoint_values, getattr(plant, "n_y", 1))
    if changing:
        setpoints: SetpointSchedule = SetpointSequences(schedules, hold=hold)
    else:
        setpoints = FixedSetpoints([schedule[0] for schedule in schedules])
    return make_env(
        plant,
        setpoints,
        num_envs=len(setpoint_values),
        d_y=d_y,
        d_a=d_a,
        alpha=alpha,
        max_steps=max_steps,
        disturbances=disturbances,
        seed=seed,
        padding=padding,
        model=model,
        randomize=plants,
    )


def make_protocol_env(
    plant: PlantSpec,
    protocol: Protocol,
    *,
    d_y: int,
    d_a: int,
    seed: int = 0,
    padding: str = "same",
    model: InternalModel | None = None,
    plants: PlantRandomization | None = None,
) -> TransformedEnv:
    """:func:`make_eval_env` for a :class:`procrl.plant.protocol.Protocol`: one copy per episode."""
    return make_eval_env(
        plant,
        protocol.setpoints,
        hold=protocol.hold,
        d_y=d_y,
        d_a=d_a,
        alpha=protocol.alpha,
        max_steps=protocol.steps,
        disturbances=protocol.disturbances,
        seed=seed,
        padding=padding,
        model=model,
        plants=plants,
    )
