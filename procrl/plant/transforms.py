"""Transforms that turn plant observations into the paper's RL state (eq. 9) and reward.

Keys added to the plant's observation (oldest sample first on every time axis):

================== ======================== ===============================================
key                shape                    content
================== ======================== ===============================================
``ye``             ``[*B, 1, 2 n_y]``       ``(y_t, sp_t - y_t)`` for the current step
                                            (then ``y_aux``, if the plant measures more)
``window``         ``[*B, d_y + 1, 2 n_y]`` ``(y, sp - y)`` at ``t - d_y … t``; before the
                                            episode start ``(0, 0)`` (padding ``rest``)
                                            or the first sample repeated (``same``)
``u_history``      ``[*B, d_a, n_u]``       ``u_{t-d_a} … u_{t-1}`` (only when ``d_a > 0``),
                                            the start input ``u_{-1}`` before the start
``u_cost_window``  ``[*B, L + 1, n_u]``     ``u_{t-L} … u_t`` for the reward, ``L = len(alpha)``
================== ======================== ===============================================
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import CatFrames, Compose, Transform, UnsqueezeTransform

from procrl.plant.ode import Y_AUX_KEY
from procrl.plant.structure import InternalModelTransform
from procrl_runtime import InternalModel

WINDOW_KEY = "window"
U_HISTORY_KEY = "u_history"
U_COST_KEY = "u_cost_window"


def check_window(d_y: object, d_a: object) -> None:
    """Raise a ``ValueError`` naming ``state.d_y``/``state.d_a`` unless both are ints >= 0."""
    for name, value in (("d_y", d_y), ("d_a", d_a)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(
                f"state.{name} must be an integer >= 0 (eq. 9 window length; 0 = memoryless), "
                f"got {value!r}"
            )


def check_alpha(alpha: object) -> tuple[float, ...]:
    """The diagonal of ``Q`` (eq. 14) as floats: non-negative and non-increasing."""
    expected = "a list of non-negative, non-increasing weights like [0.01, 0.005], or [] for Q = 0"
    if isinstance(alpha, str | bytes) or not isinstance(alpha, Sequence):
        raise ValueError(f"reward.alpha must be {expected}, got {alpha!r}")
    try:
        weights = tuple(float(a) for a in alpha)
    except (TypeError, ValueError):
        raise ValueError(f"reward.alpha must be {expected}, got {alpha!r}") from None
    if any(not a >= 0 for a in weights):
        raise ValueError(f"reward.alpha = {list(weights)} has a negative weight: {expected}")
    if any(later > earlier for earlier, later in itertools.pairwise(weights)):
        raise ValueError(
            f"reward.alpha = {list(weights)} increases: eq. 14 asks alpha_1 >= … >= alpha_da "
            "(the most recent increment weighs most)"
        )
    return weights


class TrackingError(Transform):
    """Appends the ``(y_t, sp_t - y_t)`` tuple the networks read, shaped ``[*, 1, 2 n_y]``
    (``[*, 1, 2 n_y + n_aux]`` with the measured outputs without a set-point, ``y_aux``,
    after it).

    No TorchRL transform combines two keys arithmetically, hence this one.
    """

    def __init__(
        self,
        *,
        y_key: str = "y",
        setpoint_key: str = "setpoint",
        out_key: str = "ye",
        aux_key: str | None = None,
    ):
        in_keys = [y_key, setpoint_key] + ([aux_key] if aux_key else [])
        super().__init__(in_keys=in_keys, out_keys=[out_key])

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        y_key, setpoint_key = self.in_keys[:2]
        y = next_tensordict.get(y_key)
        parts = [y, next_tensordict.get(setpoint_key) - y]
        if len(self.in_keys) == 3:
            parts.append(next_tensordict.get(self.in_keys[2]))
        next_tensordict.set(self.out_keys[0], torch.cat(parts, dim=-1).unsqueeze(-2))
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)  # a reset holds y and the set-point too

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        y_spec = observation_spec[self.in_keys[0]]
        features = 2 * y_spec.shape[-1]
        if len(self.in_keys) == 3:
            features += observation_spec[self.in_keys[2]].shape[-1]
        shape = (*y_spec.shape[:-1], 1, features)
        observation_spec[self.out_keys[0]] = Unbounded(shape, dtype=y_spec.dtype)
        return observation_spec


class InputIncrementPenalty(Transform):
    """Subtracts ``||Δu_t||_Q = sqrt(Δu_tᵀ Q Δu_t)`` (eqs. 10-14) from the plant's reward.

    ``Δu_t = [u_t - u_{t-1}, …, u_{t-L+1} - u_{t-L}]`` with ``Q = diag(alpha)``,
    ``L = len(alpha)``, read from the ``u_cost_window`` that a ``CatFrames`` keeps. With
    several inputs every input's increments count, each divided by its ``u_scale`` (the
    size of one unit of input move; none for the paper's SISO reward). No TorchRL reward
    transform computes a norm of action increments, hence this one.
    """

    def __init__(
        self,
        alpha: Sequence[float],
        *,
        window_key: str = U_COST_KEY,
        u_scale: Sequence[float] | None = None,
    ):
        super().__init__(in_keys=[window_key], out_keys=["reward"])
        # Most recent increment first, as alpha_1 weighs u_t - u_{t-1}.
        self.register_buffer("alpha", torch.tensor(check_alpha(alpha)).reshape(-1, 1))
        self.u_scale = None if u_scale is None else torch.tensor([float(s) for s in u_scale])

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        window = next_tensordict.get(self.in_keys[0])
        increments = (window[..., 1:, :] - window[..., :-1, :]).flip(-2)
        if self.u_scale is not None:
            increments = increments / self.u_scale
        penalty = (self.alpha * increments.square()).sum((-2, -1)).sqrt().unsqueeze(-1)
        next_tensordict.set("reward", next_tensordict.get("reward") - penalty)
        return next_tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict  # the penalty needs the step; reset has no reward


WINDOW_PADDINGS = {
    "rest": dict(padding="constant", padding_value=0.0),
    "same": dict(padding="same"),
}


def make_state_transforms(
    d_y: int,
    d_a: int,
    alpha: Sequence[float],
    padding: str = "same",
    model: InternalModel | None = None,
    *,
    u_scale: Sequence[float] | None = None,
    aux: bool = False,
) -> Compose:
    """Transforms that build the eq. 9 window and the eq. 13 reward from the plant keys.

    Parameters
    ----------
    d_y : int >= 0
        Past outputs in the window: it holds ``d_y + 1`` samples ``t - d_y … t``.
    d_a : int >= 0
        Past inputs ``u_{t-1} … u_{t-d_a}`` in the state (0: none).
    alpha : list of float
        Diagonal of ``Q``; its length sets how many increments the reward penalises,
        independently of ``d_a``. ``[]`` or all zeros: ``Q = 0``.
    padding : {"same", "rest"}
        The window before the episode start: the first sample repeated, or ``(0, 0)``.
    model : InternalModel or None
        The internal-model structure (``procrl.plant.structure``): the window then holds
        ``(ŷ, sp - y + z)`` instead of ``(y, sp - y)``.
    u_scale : list of float or None
        One unit of input move per input in the penalty (None: the paper's, unscaled).
    aux : bool
        The plant observes measured outputs without a set-point (``y_aux``): the window
        holds them after ``(y, sp - y)``.
    """
    check_window(d_y, d_a)
    if padding not in WINDOW_PADDINGS:
        raise ValueError(
            f"window padding must be one of {sorted(WINDOW_PADDINGS)}, got {padding!r}"
        )
    weights = check_alpha(alpha)
    transforms: list[Transform] = [
        TrackingError(aux_key=Y_AUX_KEY if aux else None)
        if model is None
        else InternalModelTransform(model, aux_key=Y_AUX_KEY if aux else None),
        CatFrames(
            N=d_y + 1, dim=-2, in_keys=["ye"], out_keys=[WINDOW_KEY], **WINDOW_PADDINGS[padding]
        ),
    ]
    penalised = any(w > 0 for w in weights)
    if d_a > 0 or penalised:
        transforms.append(UnsqueezeTransform(-2, in_keys=["u_last"], out_keys=["u_frame"]))
    if d_a > 0:
        transforms.append(_past_inputs(d_a, U_HISTORY_KEY))
    if penalised:
        transforms += [
            _past_inputs(len(weights) + 1, U_COST_KEY),
            InputIncrementPenalty(weights, u_scale=u_scale),
        ]
    return Compose(*transforms)


def _past_inputs(count: int, key: str) -> CatFrames:
    """The last ``count`` applied inputs as ``key``; before the start, the start input
    ``u_{-1}`` repeated (the plant at rest there: zero for a linear plant in deviations,
    ``u0`` for an ODE plant)."""
    return CatFrames(N=count, dim=-2, in_keys=["u_frame"], out_keys=[key], padding="same")


def policy_keys(d_a: int) -> list[str]:
    """The observation keys the actor and critic read for a state with ``d_a`` past inputs."""
    return [WINDOW_KEY, U_HISTORY_KEY] if d_a > 0 else [WINDOW_KEY]
