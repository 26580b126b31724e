"""The training config's sections as typed schemas, stored in hydra's ConfigStore.

Every group option (``conf/<group>/<option>.yaml``) and the primary config extend one of
these dataclasses in their defaults list, so hydra refuses a mistyped key or a value of
the wrong type while it composes, before anything is built; the message names the key.
The ranges and the relations between fields are checked where a section becomes a
value: ``train``, ``env`` and ``algo`` by the settings below (their ``__post_init__``),
``plant.*`` by :class:`procrl.plant.spec.PlantSpec`, ``network.*`` by
:class:`procrl.rl.networks.NetworkSpec`, ``setpoint.*`` by the set-point schedule,
``structure.*`` by :class:`procrl.plant.structure.StructureSpec`, ``state.*`` and
``reward.alpha`` by :func:`procrl.plant.transforms.make_state_transforms`,
``exploration.*`` and ``algo.loss.*`` by their builders.

Defaults live in the YAML files, with a comment each; a schema field has a default only
where an option may leave the key out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


def _check(
    section: str, name: str, value: object, kind: type, low: float = 0, *, strict: bool = False
) -> None:
    """Raise ``ValueError`` unless ``value`` is a ``kind`` (bool, int or float) ``>= low``
    (``> low`` with ``strict``)."""
    field = f"{section}.{name}"
    if kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{field} must be true or false, got {value!r}")
        return
    if kind is int:
        ok, expected = isinstance(value, int) and not isinstance(value, bool), "an integer"
    else:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        ok, expected = ok and math.isfinite(value), "a finite number"
    if not ok or not (value > low if strict else value >= low):
        bound = "" if low == -math.inf else f" {'>' if strict else '>='} {low}"
        raise ValueError(f"{field} must be {expected}{bound}, got {value!r}")


VALIDATE_ON = ("nominal", "family")


@dataclass
class TrainSettings:
    """The ``train`` section: budget, evaluation and checkpoint cadence, output."""

    total_frames: int  # collected frames (plant steps over all copies)
    eval_every_frames: int  # greedy evaluation on validation and test
    checkpoint_every_frames: int
    progress: bool  # tqdm progress bar
    baselines: bool  # at the end: the shipped controller vs tuned PI and optimum
    # where the shipped controller is chosen: the validation set-points on the nominal
    # plant, or on it and on every corner of plant.randomize (its mean return)
    validate_on: str = "nominal"
    # wall seconds of the training loop after which the run stops by itself, evaluates,
    # checkpoints and ships its best validated controller as any run does; None: no limit
    time_budget_s: float | None = None
    # frames without a better validation return after which the run stops by itself
    # and ships its best validated controller; None: it runs its total_frames
    plateau_frames: int | None = None

    def __post_init__(self) -> None:
        if self.time_budget_s is not None:
            _check("train", "time_budget_s", self.time_budget_s, float, 0, strict=True)
        if self.plateau_frames is not None:
            _check("train", "plateau_frames", self.plateau_frames, int, 1)
        if self.validate_on not in VALIDATE_ON:
            raise ValueError(
                f"train.validate_on must be one of {', '.join(VALIDATE_ON)}, got "
                f"{self.validate_on!r}"
            )
        for name in (
            "total_frames",
            "eval_every_frames",
            "checkpoint_every_frames",
        ):
            _check("train", name, getattr(self, name), int, 1)
        for name in ("progress", "baselines"):
            _check("train", name, getattr(self, name), bool, 0)


@dataclass
class EnvSettings:
    """The ``env`` section: plant copies, episode length, measurement noise, random steps."""

    num_envs: int  # plant copies stepped together
    max_steps: int  # episode length T [samples]
    noise_std: float  # Gaussian noise on the measured y [y unit]
    random_output_step: float  # per episode, a step in [-s, s] at a random sample [y unit]
    random_input_step: float  # the same on the applied input [u unit]
    random_loads: bool = False  # per episode, a step on each parameter of plant.loads

    def __post_init__(self) -> None:
        _check("env", "num_envs", self.num_envs, int, 1)
        _check("env", "max_steps", self.max_steps, int, 1)
        _check("env", "noise_std", self.noise_std, float, 0.0)
        _check("env", "random_output_step", self.random_output_step, float, 0.0)
        _check("env", "random_input_step", self.random_input_step, float, 0.0)
        _check("env", "random_loads", self.random_loads, bool)


@dataclass
class AlgoSettings:
    """The ``algo`` section's scalars (``algo.loss`` is the loss builder's own)."""

    lr_actor: float
    lr_critic: float
    grad_clip: float  # max gradient norm per network
    frames_per_batch: int  # collected per iteration, all plant copies together
    init_random_frames: int  # uniform random inputs before the policy acts
    updates_per_frame: float  # gradient updates per collected frame
    batch_size: int  # transitions per update
    buffer_size: int  # replay capacity [transitions]
    reward_scale: float | None  # rewards are stored multiplied by this (None: derived)
    policy_average: float  # EMA decay of the evaluated and shipped actor (0: off)

    def __post_init__(self) -> None:
        for name in ("lr_actor", "lr_critic", "grad_clip"):
            _check("algo", name, getattr(self, name), float, 0.0, strict=True)
        if self.reward_scale is not None:
            _check("algo", "reward_scale", self.reward_scale, float, 0.0, strict=True)
        for name in ("frames_per_batch", "batch_size", "buffer_size"):
            _check("algo", name, getattr(self, name), int, 1)
        _check("algo", "init_random_frames", self.init_random_frames, int, 0)
        _check("algo", "updates_per_frame", self.updates_per_frame, float, 0.0)
        _check("algo", "policy_average", self.policy_average, float, 0.0)
        if self.policy_average >= 1:
            raise ValueError(
                f"algo.policy_average must be a number in [0, 1), got {self.policy_average!r}"
            )
        if self.buffer_size < self.batch_size:
            raise ValueError(
                f"algo.buffer_size = {self.buffer_size} must be at least algo.batch_size = "
                f"{self.batch_size}"
            )


@dataclass
class AlgoConfig(AlgoSettings):
    """The ``algo`` section: its scalars and the loss builder (``algo.loss``, checked by
    :func:`procrl.rl.losses.make_ddpg_loss` or ``make_td3_loss``)."""

    loss: Any = MISSING


@dataclass
class StateConfig:
    """``state``: eq. 9's window, ``(y, sp - y)`` at ``t - d_y … t`` and ``u_{t-1} … u_{t-d_a}``."""

    d_y: int = MISSING
    d_a: int | None = None  # None: what the plant's dead time needs (window_inputs)


@dataclass
class RewardConfig:
    """``reward``: eqs. 10-14's input-move weights ``alpha`` (empty: tracking only)."""

    alpha: list[float] = MISSING


@dataclass
class LoggerConfig:
    """``logger``: TensorBoard event files under ``<run_dir>/tensorboard``."""

    tensorboard: bool = MISSING


@dataclass
class RandomizeConfig:
    """``plant.randomize``: the ranges of the family drawn per copy (null: nominal)."""

    gain: list[float] | None = None
    time_constant: list[float] | None = None
    delay: list[int] | None = None


@dataclass
class PlantConfig:
    """``plant``: a SISO transfer function (:class:`procrl.plant.spec.PlantSpec`)."""

    _target_: str = "procrl.plant.spec.PlantSpec"
    num: list[float] = MISSING
    den: list[float] = MISSING
    dt: float | None = MISSING
    sample_time: float | None = None  # only for a continuous plant (dt: null)
    delay: int = MISSING
    u_min: float = MISSING
    u_max: float = MISSING
    allow_unstable: bool = False
    randomize: RandomizeConfig = field(default_factory=RandomizeConfig)


@dataclass
class IdentifiedPlantConfig(PlantConfig):
    """``plant=<out>/plant/identified.yaml``: a transfer function procrl.identify fitted,
    in deviations from the record's operating point."""

    # the identification.json procrl.identify fitted this plant in; procrl.evaluate
    # protocol=robustness also drifts over the region it records
    identification: str | None = None
    # the point num/den/u_min/u_max are deviations from, and the signals' names and units
    # (procrl.runtime.OperatingPoint: u, y, u_name, y_name, u_unit, y_unit, time_unit);
    # set-points, the controller, serve and the figures then speak the plant's units
    operating_point: dict[str, Any] | None = None


@dataclass
class TransferMatrixConfig:
    """``plant=woodberry``: a transfer-function matrix with a dead time per channel
    (:class:`procrl.plant.mimo.TransferMatrix`)."""

    _target_: str = "procrl.plant.mimo.TransferMatrix"
    num: list[list[list[float]]] = MISSING
    den: list[list[list[float]]] = MISSING
    delay: list[list[int]] = MISSING
    dt: float | None = MISSING
    sample_time: float | None = None  # only for continuous channels (dt: null)
    u_min: list[float] = MISSING
    u_max: list[float] = MISSING
    y_scale: list[float] = MISSING
    u_scale: list[float] = MISSING
    y_names: list[str] = MISSING
    u_names: list[str] = MISSING


@dataclass
class ODEPlantConfig:
    """``plant=cstr``: a nonlinear process by its ODE right-hand side
    (:class:`procrl.plant.ode.ODESpec`)."""

    _target_: str = "procrl.plant.ode.ODESpec"
    rhs: Any = MISSING  # the function's _target_, _partial_: true and its parameters
    states: list[str] = MISSING
    x0: list[float] = MISSING
    u0: list[float] = MISSING
    start: str = "steady"
    inputs: list[str] = MISSING
    u_min: list[float] = MISSING
    u_max: list[float] = MISSING
    measured: list[str] = MISSING
    tracked: list[str] = MISSING
    sample_time: float = MISSING
    substeps: int = 10
    y_scale: list[float] = MISSING
    u_scale: list[float] = MISSING
    loads: dict[str, float] = field(default_factory=dict)  # parameter: largest step (±)


@dataclass
class ConstantSetpointConfig:
    """``setpoint=paper|uniform``: one set-point per episode, held
    (:class:`procrl.plant.setpoints.PiecewiseConstantSetpoints` without changes)."""

    _target_: str = "procrl.plant.setpoints.PiecewiseConstantSetpoints"
    low: float = MISSING
    high: float = MISSING
    integer: bool = MISSING


@dataclass
class SetpointStepsConfig(ConstantSetpointConfig):
    """``setpoint=steps``: ``changes`` random jumps an episode, ``min_hold`` apart."""

    changes: int = MISSING
    min_hold: int = MISSING


@dataclass
class RecurrentNetworkConfig:
    """``network=lstm`` (:class:`procrl.rl.networks.NetworkSpec`): the paper's LSTM over the
    window, ReLU in the critic's head (``NetworkSpec``'s own ``kind``, ``cell`` and
    ``activation``); ``hidden_size`` is the recipe's (``conf/recipe``) unless set."""

    _target_: str = "procrl.rl.networks.NetworkSpec"
    hidden_size: int = MISSING
    num_layers: int = MISSING
    actor: str = MISSING
    critic_sees_plant: bool = False


@dataclass
class GRUNetworkConfig(RecurrentNetworkConfig):
    """``network=gru``: the same with a GRU cell."""

    cell: str = "gru"


@dataclass
class MLPNetworkConfig:
    """``network=mlp``: feed-forward, so without a recurrent cell."""

    _target_: str = "procrl.rl.networks.NetworkSpec"
    kind: str = "mlp"
    hidden_size: int = MISSING
    num_layers: int = MISSING
    actor: str = MISSING
    critic_sees_plant: bool = False


@dataclass
class InternalModelConfig:
    """``structure=internal_model`` (:class:`procrl.plant.structure.StructureSpec`): the
    model, the trim and the mismatch filter; ``StructureSpec``'s other fields keep their
    defaults (:class:`InternalModelFullConfig` holds them)."""

    _target_: str = "procrl.plant.structure.StructureSpec"
    kind: str = "internal_model"
    trim_gain: float = MISSING
    trim_band: float = MISSING
    mismatch_filter: float = MISSING
    predict: bool = False


@dataclass
class InternalModelFullConfig(InternalModelConfig):
    """``structure=internal_model_full`` (``experiment=cstr``, ``experiment=robust``), and
    the structure files procrl.identify writes, which name it in their defaults list:
    every field of ``StructureSpec``. Merged over ``structure=internal_model`` it adds
    these keys at their defaults (and sets them back to those: a file names it first)."""

    training_mismatch_filter: float | None = None
    training_trim_band: float | None = None
    mismatch_channel: bool = False
    trim_rest_gain: float = 0.0
    model: str = "linearised"
    model_aux: bool = False


@dataclass
class NoStructureConfig:
    """``structure=none``: the actor alone, as the paper's."""

    _target_: str = "procrl.plant.structure.StructureSpec"
    kind: str = "none"


@dataclass
class GaussianExplorationConfig:
    """``exploration=gaussian`` (:func:`procrl.rl.agents.make_gaussian_exploration`)."""

    _target_: str = "procrl.rl.agents.make_gaussian_exploration"
    _partial_: bool = True
    sigma_init: float = MISSING
    sigma_end: float = MISSING


@dataclass
class OUExplorationConfig:
    """``exploration=ou`` (:func:`procrl.rl.agents.make_ou_exploration`)."""

    _target_: str = "procrl.rl.agents.make_ou_exploration"
    _partial_: bool = True
    sigma: float = MISSING
    theta: float = MISSING
    eps_end: float = MISSING


@dataclass
class TrainingConfig:
    """The primary training config (``conf/config.yaml``); the groups' nodes are typed by
    the schema their chosen option extends."""

    seed: int = MISSING
    resume: str | None = None
    init: str | None = None
    init_gain: bool = True
    warm_start: str | None = None
    run_dir: str = MISSING
    state: StateConfig = field(default_factory=StateConfig)
    env: EnvSettings = MISSING
    train: TrainSettings = MISSING
    algo: AlgoConfig = MISSING
    reward: RewardConfig = field(default_factory=RewardConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    plant: Any = MISSING
    setpoint: Any = MISSING
    network: Any = MISSING
    structure: Any = MISSING
    exploration: Any = MISSING


# (group, name, schema): a YAML option names its schema first in its defaults list
SCHEMAS = (
    (None, "training_schema", TrainingConfig),
    ("algo", "schema", AlgoConfig),
    ("reward", "schema", RewardConfig),
    ("logger", "schema", LoggerConfig),
    ("plant", "schema", PlantConfig),
    ("plant", "identified_schema", IdentifiedPlantConfig),
    ("plant", "mimo_schema", TransferMatrixConfig),
    ("plant", "ode_schema", ODEPlantConfig),
    ("setpoint", "constant_schema", ConstantSetpointConfig),
    ("setpoint", "steps_schema", SetpointStepsConfig),
    ("network", "recurrent_schema", RecurrentNetworkConfig),
    ("network", "gru_schema", GRUNetworkConfig),
    ("network", "mlp_schema", MLPNetworkConfig),
    ("structure", "internal_model_schema", InternalModelConfig),
    ("structure", "internal_model_full_schema", InternalModelFullConfig),
    ("structure", "none_schema", NoStructureConfig),
    ("exploration", "gaussian_schema", GaussianExplorationConfig),
    ("exploration", "ou_schema", OUExplorationConfig),
)


def register() -> None:
    """Store the schemas in hydra's ConfigStore (done on import; storing again replaces)."""
    store = ConfigStore.instance()
    for group, name, node in SCHEMAS:
        store.store(group=group, name=name, node=node)


register()
