"""The agent: networks wrapped as TorchRL actor and critic, and exploration noise."""

from __future__ import annotations

from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs import EnvBase
from torchrl.modules import (
    Actor,
    AdditiveGaussianModule,
    OrnsteinUhlenbeckProcessModule,
    ValueOperator,
)

from procrl.plant.process import PLANT_KEY
from procrl.plant.transforms import U_HISTORY_KEY, WINDOW_KEY, policy_keys
from procrl.rl.networks import Dims, NetworkSpec

STATE_ENCODING_KEY = "state_encoding"  # the critic's encoding of s_t (see make_critic)


def dims_from_env(
    env: EnvBase,
    y_scale: float | tuple[float, ...] = 1.0,
    y_offset: float | tuple[float, ...] = 0.0,
    u_start: float | tuple[float, ...] = 0.0,
) -> Dims:
    """Window length, feature and input sizes and actuator bounds, read from the env's
    specs; the window's normalisation (one number, or one per feature) given."""
    observation = env.observation_spec
    action = env.action_spec_unbatched
    window = observation[WINDOW_KEY].shape
    d_a = observation[U_HISTORY_KEY].shape[-2] if U_HISTORY_KEY in observation else 0
    n_u = action.shape[-1]
    low, high = action.space.low.reshape(-1), action.space.high.reshape(-1)
    if n_u == 1:
        u_min, u_max = float(low.min()), float(high.max())
    else:
        u_min, u_max = tuple(low.tolist()), tuple(high.tolist())
    plant = observation[PLANT_KEY].shape[-1] if PLANT_KEY in observation else 0
    return Dims(
        n_plant=plant,
        window=window[-2],
        n_features=window[-1],
        d_a=d_a,
        n_u=n_u,
        u_min=u_min,
        u_max=u_max,
        y_scale=tuple(y_scale) if isinstance(y_scale, tuple | list) else float(y_scale),
        y_offset=tuple(y_offset) if isinstance(y_offset, tuple | list) else float(y_offset),
        u_start=tuple(u_start) if isinstance(u_start, tuple | list) else float(u_start),
    )


def actuator_span(spec) -> float:
    """``u_max - u_min`` of an action spec [u unit] (the largest, for several inputs)."""
    return float((spec.space.high - spec.space.low).max())


def make_actor(spec: NetworkSpec, dims: Dims, env: EnvBase) -> Actor:
    """The deterministic policy ``u_t = mu(s_t)`` reading the state keys of ``env``."""
    return Actor(
        spec.make_actor(dims),
        in_keys=policy_keys(dims.d_a),
        spec=env.action_spec_unbatched,
    )


def make_critic(spec: NetworkSpec, dims: Dims) -> TensorDictSequential:
    """``Q(s_t, u_t)`` written to ``state_action_value``, in two stages.

    The critic's state encoding (its RNN over the window, a function of ``s_t`` alone)
    is written to ``state_encoding`` and read by the value head with ``u_t`` and the past
    inputs: the paper's critic, its final hidden state and the action into one
    feed-forward layer. An asymmetric critic (``network.critic_sees_plant``) also reads
    each copy's ``plant_parameters`` there.
    """
    critic = spec.make_critic(dims)
    history = [U_HISTORY_KEY] if dims.d_a > 0 else []
    plant = [PLANT_KEY] if spec.critic_sees_plant else []
    return TensorDictSequential(
        TensorDictModule(critic.state_encoder, in_keys=[WINDOW_KEY], out_keys=[STATE_ENCODING_KEY]),
        ValueOperator(critic.value_head, in_keys=["action", STATE_ENCODING_KEY, *history, *plant]),
    )


def make_gaussian_exploration(
    actor: TensorDictModule,
    env: EnvBase,
    annealing_frames: int,
    *,
    sigma_init: float = 0.1,
    sigma_end: float = 0.01,
) -> TensorDictSequential:
    """The actor plus Gaussian noise, annealed linearly over ``annealing_frames`` (a
    training run's ``train.total_frames``).

    ``sigma_init``/``sigma_end`` are fractions of the actuator range ``u_max - u_min``,
    so one setting carries over between plants. The noise is off under
    ``ExplorationType.DETERMINISTIC``.
    """
    spec = env.action_spec_unbatched
    span = actuator_span(spec)
    _check_sigma(sigma_init, sigma_end, annealing_frames)
    spans = (spec.space.high - spec.space.low).reshape(-1)
    # inputs of different ranges: each input's noise in proportion to its own range
    relative = {} if bool((spans == spans[0]).all()) else {"std": (spans / span).tolist()}
    noise = AdditiveGaussianModule(
        spec,
        sigma_init=sigma_init * span,
        sigma_end=sigma_end * span,
        annealing_num_steps=annealing_frames,
        safe=True,
        **relative,
    )
    return TensorDictSequential(actor, noise)


def make_ou_exploration(
    actor: TensorDictModule,
    env: EnvBase,
    annealing_frames: int,
    *,
    sigma: float = 0.1,
    theta: float = 0.15,
    eps_end: float = 0.1,
) -> TensorDictSequential:
    """The actor plus Ornstein-Uhlenbeck noise (``sigma`` as a fraction of the actuator
    range), its factor annealed linearly from 1 to ``eps_end`` over ``annealing_frames``.

    The process restarts at every episode start (``is_init`` from ``InitTracker``).
    """
    spec = env.action_spec_unbatched
    span = actuator_span(spec)
    _check_sigma(sigma, 0.0, annealing_frames)
    noise = OrnsteinUhlenbeckProcessModule(
        spec,
        eps_init=1.0,
        eps_end=eps_end,
        annealing_num_steps=annealing_frames,
        theta=theta,
        sigma=sigma * span,
        dt=1.0,
        safe=True,
    )
    return TensorDictSequential(actor, noise)


def _check_sigma(sigma_init: float, sigma_end: float, annealing_frames: int) -> None:
    if not sigma_init >= sigma_end >= 0:
        raise ValueError(
            "exploration sigma must satisfy sigma_init >= sigma_end >= 0 (fractions of the "
            f"actuator range), got sigma_init={sigma_init}, sigma_end={sigma_end}"
        )
    if annealing_frames < 1:
        raise ValueError(f"the exploration's annealing frames must be >= 1, got {annealing_frames}")


def noise_module(policy: TensorDictSequential):
    """The exploration module of a policy built above (to anneal it by collected frames)."""
    return next(m for m in policy.module if hasattr(m, "step"))


def set_annealed(noise, frames: int) -> None:
    """Put the exploration noise where its linear anneal is after ``frames`` frames, in
    one step: TorchRL's ``step(frames)`` decays frame by frame, about 50 µs each here,
    which a jump of thousands (a time budget's) cannot afford."""
    fraction = min(frames / noise.annealing_num_steps, 1.0)
    if isinstance(noise, OrnsteinUhlenbeckProcessModule):  # buffers: no gradient
        noise.eps.copy_(noise.eps_init + (noise.eps_end - noise.eps_init) * fraction)
    else:
        noise.sigma.copy_(noise.sigma_init + (noise.sigma_end - noise.sigma_init) * fraction)


def noise_sigma(noise) -> float:
    """The exploration noise's current scale in input units, as logged (``train/sigma``):
    the Gaussian's standard deviation, or the Ornstein-Uhlenbeck process's driving
    ``sigma`` times its annealing factor (with ``dt = 1`` its stationary std is larger
    by ``1 / sqrt(theta (2 - theta))``, 1.9 at ``theta = 0.15``)."""
    if isinstance(noise, OrnsteinUhlenbeckProcessModule):
        return float(noise.eps) * float(noise.ou.sigma)
    return float(noise.sigma)
