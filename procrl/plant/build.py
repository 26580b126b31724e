"""The plant-side objects of a config tree: the nominal plant, its drift family, the
internal model around it and the training env, each refused with a
:class:`~procrl.config.ConfigError` that names the field."""

from __future__ import annotations

import itertools

import control
import numpy as np
from omegaconf import DictConfig, OmegaConf, open_dict
from torchrl.envs import TransformedEnv

from procrl.config import ConfigError, EnvSettings, build
from procrl.plant.disturbances import Disturbances
from procrl.plant.env import make_env
from procrl.plant.family import PlantRandomization
from procrl.plant.mimo import TransferMatrix
from procrl.plant.ode import ODESpec
from procrl.plant.protocol import TEST, VALIDATION, Protocol, range_protocols
from procrl.plant.setpoints import PiecewiseConstantSetpoints, SetpointSchedule
from procrl.plant.spec import PlantSpec
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl_runtime import InternalModel, OperatingPoint


def make_plant(node: DictConfig) -> PlantSpec:
    """The nominal plant of a ``plant`` config node (its ``randomize`` ranges aside)."""
    return build(_plant_arguments(node))


def make_randomization(node: DictConfig, plant: PlantSpec) -> PlantRandomization | None:
    """The family of ``plant.randomize`` around ``plant`` (None: the nominal plant only)."""
    ranges = OmegaConf.to_container(node, resolve=True).get("randomize")
    try:
        return PlantRandomization.from_config(ranges, plant)
    except ValueError as error:
        raise ConfigError(str(error)) from None


def make_structure(
    node: DictConfig, plant: PlantSpec, *, training: bool = False
) -> InternalModel | None:
    """The internal model of the ``structure`` config node around ``plant`` (its nominal
    model, whatever family the env draws), or None for ``structure=none``; ``training``:
    the training env's (``structure.training_mismatch_filter``), else the shipped one."""
    try:
        spec = build(node)
        return make_internal_model(plant, spec.for_training() if training else spec)
    except ValueError as error:
        raise ConfigError(str(error)) from None


# keys of a plant node PlantSpec does not take: the model is in deviations from its point
NOT_ARGUMENTS = ("randomize", "identification", "operating_point")


def make_operating_point(node: DictConfig) -> OperatingPoint | None:
    """The ``plant.operating_point`` of a plant node: the plant's units (None: its model's
    variables are the plant's own, as for the paper's plant)."""
    fields = OmegaConf.to_container(node, resolve=True).get("operating_point")
    try:
        return OperatingPoint.from_dict(fields)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"plant.{error}") from None


def training_setpoints(
    setpoints: SetpointSchedule, point: OperatingPoint | None
) -> SetpointSchedule:
    """The ``setpoint`` schedule as the env draws it: given in the plant's units, taken in
    deviations from the operating point's output."""
    if point is None:
        return setpoints
    if not isinstance(setpoints, PiecewiseConstantSetpoints):
        raise ConfigError(
            f"a plant with an operating point takes set-points in a range (setpoint=uniform, "
            f"paper or steps), got {type(setpoints).__name__}"
        )
    return setpoints.relative_to(point.y)


def _plant_arguments(node: DictConfig) -> DictConfig:
    if not any(key in node for key in NOT_ARGUMENTS):
        return node
    copy = node.copy()
    with open_dict(copy):
        for key in NOT_ARGUMENTS:
            copy.pop(key, None)
    return copy


PAPER_D_A = 2  # the paper's past inputs: the inputs in flight of its plant


def window_inputs(d_a: int | None, plant, model) -> int:
    """``state.d_a``, or for ``null`` what the plant's dead time needs: with the
    prediction over the dead time (``structure.predict``) of one loop the paper's
    :data:`PAPER_D_A` (the prediction holds the inputs in flight), else every input
    still in flight, ``max(deg a_ij) - 1`` over the plant's discrete channels
    ``b_ij(z) / a_ij(z)`` (dead time included; the paper plant's 2, an FOPDT with 4.5
    samples of dead time 5, the column's 7), at least :data:`PAPER_D_A`."""
    if d_a is not None:
        return d_a
    if isinstance(plant, PlantSpec) and getattr(model, "predict", False):
        return PAPER_D_A
    if isinstance(plant, PlantSpec):
        channels = [plant.system]
    elif isinstance(plant, TransferMatrix):
        channels = [plant.channel(i, j) for i in range(plant.n_y) for j in range(plant.n_u)]
    else:  # an ODE acts on its input at once
        return PAPER_D_A
    orders = [len(np.trim_zeros(np.ravel(control.tfdata(g)[1]), "f")) - 1 for g in channels]
    return max(PAPER_D_A, max(orders) - 1)


def make_training_env(
    cfg: DictConfig,
    env: EnvSettings,
    plant: PlantSpec,
    setpoints: SetpointSchedule,
    *,
    seed: int,
    padding: str,
    model: InternalModel | None,
    d_a: int,
) -> TransformedEnv:
    """The training env of a config: ``env.num_envs`` copies of ``plant`` (drawn from its
    ``plant.randomize`` family), with the config's window (``state.d_y``, ``d_a`` past
    inputs: :func:`window_inputs`), reward (``reward.alpha``) and disturbances
    (``env.*``)."""
    try:
        return make_env(
            plant,
            setpoints,
            num_envs=env.num_envs,
            d_y=cfg.state.d_y,
            d_a=d_a,
            alpha=list(cfg.reward.alpha),
            max_steps=env.max_steps,
            seed=seed,
            disturbances=Disturbances.from_env(env, getattr(plant, "loads", ())),
            randomize=make_randomization(cfg.plant, plant),
            padding=padding,
            model=model,
            privileged=bool(cfg.network.get("critic_sees_plant", False)),
        )
    except ValueError as error:  # the window, alpha or a critic that cannot see the plant
        raise ConfigError(str(error)) from None


def setpoint_range(setpoints: SetpointSchedule) -> tuple[float, float]:
    """The training set-points' range ``[low, high]`` (every output's)."""
    low, high = getattr(setpoints, "low", None), getattr(setpoints, "high", None)
    if low is None or high is None:
        raise ConfigError(
            f"a plant with several outputs or an ODE needs set-points drawn in a range "
            f"(setpoint.low/high), got {type(setpoints).__name__}"
        )
    return float(low), float(high)


def check_setpoint_range(plant: TransferMatrix | ODESpec, low: float, high: float) -> None:
    """Refuse training set-points the plant cannot hold at steady state within its
    actuator limits: every corner of the set-point box for a square matrix, the range of
    steady outputs over the inputs for an ODE plant."""
    if isinstance(plant, ODESpec):
        points = plant.operating_points()
        for name in plant.tracked:
            values = points[:, plant.states.index(name)]
            reach = (float(values.min()), float(values.max()))
            if low < reach[0] - 1e-9 or high > reach[1] + 1e-9:
                raise ConfigError(
                    f"set-points in [{low}, {high}] but at steady state {name} reaches only "
                    f"[{reach[0]:.4g}, {reach[1]:.4g}] with {list(plant.inputs)} in "
                    f"[{list(plant.u_min)}, {list(plant.u_max)}]: narrow setpoint.low/high"
                )
        return
    gain = plant.steady_state_gain
    if gain.shape[0] != gain.shape[1]:
        return  # a non-square plant holds no unique steady input; nothing to check
    for corner in itertools.product((low, high), repeat=plant.n_y):
        u = np.linalg.solve(gain, np.asarray(corner))
        if np.any(u < np.asarray(plant.u_min) - 1e-9) or np.any(u > np.asarray(plant.u_max) + 1e-9):
            raise ConfigError(
                f"the set-point {list(corner)} needs the steady inputs "
                f"{np.round(u, 4).tolist()}, outside u in [{list(plant.u_min)}, "
                f"{list(plant.u_max)}]: narrow setpoint.low/high"
            )


def window_normalisation(
    plant: PlantSpec | TransferMatrix | ODESpec, setpoints: SetpointSchedule
) -> tuple[float | tuple[float, ...], float | tuple[float, ...]]:
    """``(y_scale, y_offset)`` of the networks' window: for the SISO transfer function
    one number, the largest set-point (at least 1); otherwise one per feature, the
    tracked outputs centred on the set-point range and divided by its half-width (their
    errors by the half-width), measured outputs without a set-point centred and scaled
    on their range of steady states over the inputs."""
    if isinstance(plant, PlantSpec):
        return max(setpoints.magnitude, 1.0), 0.0
    low, high = setpoint_range(setpoints)
    centre, half = (low + high) / 2, max((high - low) / 2, 1e-6)
    scale = [half] * plant.n_y * 2
    offset = [centre] * plant.n_y + [0.0] * plant.n_y
    if isinstance(plant, ODESpec) and plant.n_aux:
        points = plant.operating_points()
        for name in plant.measured:
            if name not in plant.tracked:
                values = points[:, plant.states.index(name)]
                offset.append(float(values.max() + values.min()) / 2)
                scale.append(max(float(values.max() - values.min()) / 2, 1e-6))
    return tuple(scale), tuple(offset)


def make_protocols(
    plant: PlantSpec | TransferMatrix | ODESpec,
    setpoints: SetpointSchedule,
    point: OperatingPoint | None = None,
) -> tuple[Protocol, Protocol]:
    """The validation and test protocols of a run: the paper's for a SISO transfer
    function in its own variables, :func:`procrl.plant.protocol.range_protocols` of the
    set-point range (in deviations) for one with an operating point and for the others."""
    if isinstance(plant, PlantSpec) and point is None:
        return VALIDATION, TEST
    return range_protocols(*setpoint_range(setpoints), getattr(plant, "n_y", 1))


def plant_model(plant: object) -> dict | None:
    """The nominal plant as the runtime's model of it records it (its state space, dead
    time included; an ODE plant's own right-hand side): what ``procrl-plant-server
    model=<this file>`` simulates. None for a plant the model cannot hold (an unstable
    or integrating one)."""
    nonlinear = "nonlinear" if hasattr(plant, "rhs") else "linearised"
    try:
        model = make_internal_model(plant, StructureSpec(model=nonlinear))
    except ValueError:
        return None
    return None if model is None else model.as_dict()
