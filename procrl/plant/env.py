"""Builders of the transformed environments for training and for evaluation."""

from __future__ import annotations

from collections.abc import Sequence

from torchrl.envs import Compose, InitTracker, RewardSum, StepCounter, TransformedEnv

from procrl.plant.family import PlantRandomization
from procrl.plant.lti import LTIPlant, PlantSpec
from procrl.plant.protocol import EVAL_ALPHA, EVAL_STEPS, TEST_SETPOINTS, Protocol
from procrl.plant.setpoints import FixedSetpoints, SetpointSchedule, SetpointSequences
from procrl.plant.transforms import make_state_transforms
from procrl.runtime import InternalModel


def make_env(
    plant: PlantSpec,
    setpoints: SetpointSchedule,
    *,
    num_envs: int = 1,
    d_y: int = 2,
    d_a: int = 2,
    alpha: Sequence[float] = EVAL_ALPHA,
    max_steps: int = 200,
    noise_std: float = 0.0,
    disturbance_size: float = 0.0,
    disturbance_time: int = 0,
    input_disturbance_size: float = 0.0,
    input_disturbance_time: int = 0,
    random_output_step: float = 0.0,
    random_input_step: float = 0.0,
    randomize: PlantRandomization | None = None,
    seed: int | None = None,
    padding: str = "same",
    model: InternalModel | None = None,
) -> TransformedEnv:
    """The plant of batch ``[num_envs]`` with the eq. 9 state, the eq. 13 reward and a time limit.

    Parameters
    ----------
    plant : PlantSpec
        The process and its actuator limits.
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
    noise_std : float >= 0
        Std of Gaussian noise on the measured ``y`` [y unit].
    disturbance_size : float
        Step output disturbance [y unit], added from sample ``disturbance_time`` on.
    input_disturbance_size : float
        Unmeasured step added to the applied input [u unit] from the move of sample
        ``input_disturbance_time`` on.
    random_output_step, random_input_step : float >= 0
        Per copy and episode, an unmeasured step of a size drawn in ``[-s, s]`` at a
        random sample, on the output [y unit] or on the applied input [u unit].
    randomize : PlantRandomization or None
        A family of plants around ``plant``, one drawn per copy at every reset.
    seed : int or None
        Seed of the env's generator (set-points, noise, drawn plants).
    padding : {"same", "rest"}
        The window before the start (``NetworkSpec.window_padding`` of the controller).
    model : InternalModel or None
        The internal-model structure around the actor (``procrl.plant.structure``), or none.
    """
    # num_envs, max_steps and the noise are checked where the config is read
    # (procrl.config.EnvSettings), the window and alpha by make_state_transforms.
    state = make_state_transforms(d_y, d_a, alpha, padding, model)  # validates before the plant
    base = LTIPlant(
        plant,
        setpoints,
        horizon=max_steps,
        batch_size=[num_envs],
        noise_std=noise_std,
        disturbance_size=disturbance_size,
        disturbance_time=disturbance_time,
        input_disturbance_size=input_disturbance_size,
        input_disturbance_time=input_disturbance_time,
        random_output_step=random_output_step,
        random_input_step=random_input_step,
        randomize=randomize,
        seed=seed,
    )
    return TransformedEnv(
        base,
        Compose(*state, StepCounter(max_steps=max_steps), InitTracker(), RewardSum()),
    )


def make_eval_env(
    plant: PlantSpec,
    setpoint_values: Sequence[float] | Sequence[Sequence[float]] = TEST_SETPOINTS,
    *,
    hold: int = 50,
    d_y: int = 2,
    d_a: int = 2,
    alpha: Sequence[float] = EVAL_ALPHA,
    max_steps: int = EVAL_STEPS,
    noise_std: float = 0.0,
    disturbance_size: float = 0.0,
    disturbance_time: int = 0,
    input_disturbance_size: float = 0.0,
    input_disturbance_time: int = 0,
    seed: int = 0,
    padding: str = "same",
    model: InternalModel | None = None,
) -> TransformedEnv:
    """One plant copy per set-point, from rest, scored with the protocol's fixed ``alpha``.

    ``setpoint_values`` holds one number per copy (a constant set-point), or one sequence
    per copy (a change schedule, each value held ``hold`` samples).
    """
    if all(isinstance(v, Sequence) for v in setpoint_values):
        setpoints: SetpointSchedule = SetpointSequences(setpoint_values, hold=hold)
    else:
        setpoints = FixedSetpoints(setpoint_values)
    return make_env(
        plant,
        setpoints,
        num_envs=len(setpoint_values),
        d_y=d_y,
        d_a=d_a,
        alpha=alpha,
        max_steps=max_steps,
        noise_std=noise_std,
        disturbance_size=disturbance_size,
        disturbance_time=disturbance_time,
        input_disturbance_size=input_disturbance_size,
        input_disturbance_time=input_disturbance_time,
        seed=seed,
        padding=padding,
        model=model,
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
        noise_std=protocol.noise_std,
        disturbance_size=protocol.disturbance_size,
        disturbance_time=protocol.disturbance_time,
        input_disturbance_size=protocol.input_disturbance_size,
        input_disturbance_time=protocol.input_disturbance_time,
        seed=seed,
        padding=padding,
        model=model,
    )
