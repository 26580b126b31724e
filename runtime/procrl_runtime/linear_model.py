"""The internal model of one linear loop (:class:`InternalModel`): the plant's nominal
state space beside it, driven by the applied input, with the trim that makes every rest
point offset-free; and the prediction over the dead time (:func:`prediction`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def prediction(a, b, c, d, paired_input) -> tuple[list[int], np.ndarray, np.ndarray]:
    """The Smith predictor's view of a linear model: for each output ``i`` the horizon
    ``h_i`` (its paired channel's samples of dead time: the leading zero Markov
    parameters ``C_i B_j + D_ij, C_i A B_j, …``) and the matrices of
    ``ŷ(t + h | t) = P x̂_t + Q u_{t-1}``, the model's output ``h_i`` samples ahead from
    the inputs already applied (the inputs still to come held at ``u_{t-1}``: only
    other loops' inputs, which reach output ``i`` sooner, are assumed).

    ``P_i = C_i A^h``, ``Q_i = C_i (I + A + … + A^{h-1}) B + D_i``; ``h = 0`` gives
    ``P = C``, ``Q = D``: the model's output now."""
    a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=np.float64)) for m in (a, b, c, d))
    n_x = a.shape[0]
    horizons, rows_p, rows_q = [], [], []
    for i, j in enumerate(paired_input):
        markov, power = [c[i] @ b[:, j] + d[i, j]], np.eye(n_x)
        for _ in range(n_x):
            power = power @ a
            markov.append(c[i] @ power @ b[:, j])
        scale = max(abs(m) for m in markov)
        h = next(k for k, m in enumerate(markov) if abs(m) > 1e-9 * scale) if scale else 0
        power, total = np.eye(n_x), np.zeros((n_x, n_x))
        for _ in range(h):
            total, power = total + power, power @ a
        horizons.append(int(h))
        rows_p.append(c[i] @ power)
        rows_q.append(c[i] @ total @ b + d[i])
    return horizons, np.array(rows_p), np.array(rows_q)


BOUND_TOLERANCE = 1e-6  # an input this close to a bound [actuator spans] sits at it


class InternalModel:
    """The internal-model (IMC) structure around a controller: the nominal model beside
    the plant and an integral trim, stepped one sample at a time (numpy, float64).

    The model runs on the applied input, ``x̂_{t+1} = A x̂_t + B u_t``,
    ``ŷ_{t+1} = C x̂_{t+1} + D u_t``, from rest. The actor sees ``(ŷ_t, ê_t)`` with
    ``ê_t = sp_t - y_t + z_t`` (with ``mismatch_filter`` ``τ > 0``,
    ``ê_t = sp_t - ŷ_t - m_t + z_t``, ``m`` the plant-model mismatch ``y - ŷ`` through a
    first-order low-pass of ``τ`` samples: the classical IMC filter); the trim
    integrates a saturated error,
    ``z_{t+1} = z_t + trim_gain · clip(sp_t - y_t, -trim_band, trim_band)``, frozen while
    ``u_t`` sits at a bound and the error pushes further. At any rest point with the input
    inside its bounds ``z`` is constant, so ``sp = y``: offset-free for any actor and any
    stable plant. ``procrl.plant.structure.InternalModelTransform`` is the batched torch form
    that training steps; this one serves :class:`procrl.rl.controller.Controller` and
    :class:`OnnxController` (no torch here, so the runtime stays torch-free).

    Parameters
    ----------
    a, b, c, d : array-like
        The nominal model's state-space matrices (``n_x × n_x``, ``n_x × 1``,
        ``1 × n_x``, ``1 × 1``), stable.
    trim_gain : float >= 0
        ``k_z``, the trim's integral gain per sample.
    trim_band : float > 0
        ``b``, the error's saturation before it is integrated [y unit].
    u_min, u_max : float
        The actuator limits (the anti-windup's bounds) [u unit].
    direction : {1, -1}
        The sign of the model's static gain: which way a bound "pushes further".
    mismatch_filter : float >= 0
        ``τ``, the time constant of the mismatch's low-pass [samples]; 0: none.
    mismatch_channel : bool
        The actor also sees the plant-model mismatch ``y_t - ŷ_t`` as a third feature of
        each sample, ``(ŷ_t, ê_t, y_t - ŷ_t)``: a model error apart from a set-point step.
    trim_rest_gain : float >= 0
        ``k_r``: while the loop rests (``|y_t - y_{t-1}| <= trim_band`` and the set-point
        unchanged) the trim also integrates the whole error, ``z += k_r (sp_t - y_t)``:
        a sustained offset goes at that rate, not at the band's ``k_z b``; 0: off.
    predict : bool
        The actor sees the model's output over its dead time instead of now (the Smith
        predictor's): ``(ŷ(t + h | t), ê_t)`` with ``ŷ(t + h | t)`` from the inputs
        already applied (:func:`prediction`) and
        ``ê_t = sp_t - ŷ(t + h | t) - (y_t - ŷ_t) + z_t`` (the filtered mismatch ``m_t``
        for ``y_t - ŷ_t`` with ``mismatch_filter``). At rest the prediction is ``ŷ``.
    """

    def __init__(
        self,
        *,
        a,
        b,
        c,
        d,
        trim_gain: float,
        trim_band: float,
        u_min: float,
        u_max: float,
        direction: float,
        mismatch_filter: float = 0.0,
        mismatch_channel: bool = False,
        trim_rest_gain: float = 0.0,
        predict: bool = False,
    ) -> None:
        self.a, self.b, self.c, self.d = (
            np.atleast_2d(np.asarray(m, dtype=np.float64)) for m in (a, b, c, d)
        )
        n_x = self.a.shape[0]
        shapes = (self.a.shape, self.b.shape, self.c.shape, self.d.shape)
        if shapes != ((n_x, n_x), (n_x, 1), (1, n_x), (1, 1)):
            raise ValueError(f"an internal model needs SISO state-space matrices, got {shapes}")
        if not (math.isfinite(trim_gain) and trim_gain >= 0):
            raise ValueError(f"structure.trim_gain must be a number >= 0, got {trim_gain!r}")
        if not trim_band > 0:
            raise ValueError(f"structure.trim_band must be a number > 0, got {trim_band!r}")
        if direction not in (1, -1):
            raise ValueError(f"an internal model's direction is 1 or -1, got {direction!r}")
        if not (math.isfinite(mismatch_filter) and mismatch_filter >= 0):
            raise ValueError(
                "structure.mismatch_filter must be a number >= 0 [samples], "
                f"got {mismatch_filter!r}"
            )
        self.mismatch_filter = float(mismatch_filter)
        self.mismatch_channel = bool(mismatch_channel)
        if not (math.isfinite(trim_rest_gain) and trim_rest_gain >= 0):
            raise ValueError(
                f"structure.trim_rest_gain must be a number >= 0, got {trim_rest_gain!r}"
            )
        self.trim_rest_gain = float(trim_rest_gain)
        if not isinstance(predict, bool):
            raise ValueError(f"structure.predict must be true or false, got {predict!r}")
        self.predict = predict
        (self.horizon,), p, q = prediction(self.a, self.b, self.c, self.d, [0])
        self._prediction = p[0], float(q[0, 0])
        self.smoothing = mismatch_smoothing(self.mismatch_filter)
        self.trim_gain, self.trim_band = float(trim_gain), float(trim_band)
        self.u_min, self.u_max, self.direction = float(u_min), float(u_max), float(direction)
        self._tolerance = BOUND_TOLERANCE * (self.u_max - self.u_min)
        self.reset()

    def as_dict(self) -> dict[str, Any]:
        """What a controller file or an exported model records (JSON-able)."""
        return {
            "kind": "internal_model",
            **{name: getattr(self, name).tolist() for name in ("a", "b", "c", "d")},
            "trim_gain": self.trim_gain,
            "trim_band": self.trim_band,
            "u_min": self.u_min,
            "u_max": self.u_max,
            "direction": self.direction,
            "mismatch_filter": self.mismatch_filter,
            **({"mismatch_channel": True} if self.mismatch_channel else {}),
            **({"trim_rest_gain": self.trim_rest_gain} if self.trim_rest_gain else {}),
            **({"predict": True} if self.predict else {}),
        }

    @classmethod
    def from_dict(cls, fields: Mapping[str, Any]) -> InternalModel:
        return cls(**{k: v for k, v in fields.items() if k != "kind"})

    def reset(self) -> None:
        """Model at rest at zero, trim zero (as the plant at the start of an episode)."""
        self.x = np.zeros(self.a.shape[0])
        self.trim = 0.0
        self.u_last = 0.0
        self.mismatch = 0.0  # m_{t-1}, the filtered y - ŷ of the last sample
        self.previous = (math.nan, math.nan)  # (y_{t-1}, sp_{t-1}): none before the start

    @property
    def y_model(self) -> float:
        """``ŷ_t``, the model's output for the inputs applied so far."""
        return float(self.c[0] @ self.x + self.d[0, 0] * self.u_last)

    @property
    def y_predicted(self) -> float:
        """``ŷ(t + h | t)``: the model's output :attr:`horizon` samples ahead, from the
        inputs applied so far (``ŷ_t`` for a model without dead time)."""
        p, q = self._prediction
        return float(p @ self.x + q * self.u_last)

    def _mismatch(self, y: float) -> float:
        """``m_t``: the filtered mismatch with the measured ``y_t``."""
        return self.mismatch + self.smoothing * (float(y) - self.y_model - self.mismatch)

    def features(self, *, y: float, setpoint: float) -> tuple[float, ...]:
        """``(ŷ_t, ê_t)`` (and ``y_t - ŷ_t`` with the mismatch channel): what the actor's
        window holds for the measured ``y_t``."""
        y_model = self.y_model
        if not self.mismatch_filter:
            error = float(setpoint) - float(y) + self.trim
        else:
            error = float(setpoint) - y_model - self._mismatch(y) + self.trim
        shown = y_model
        if self.predict:  # the same error, against the output the next input meets
            shown = self.y_predicted
            error -= shown - y_model
        if self.mismatch_channel:
            return shown, error, float(y) - y_model
        return shown, error

    def advance(self, *, y: float, setpoint: float, u: float) -> None:
        """After ``u_t`` (clipped) was applied for the sample that measured ``y_t``."""
        if self.mismatch_filter:
            self.mismatch = self._mismatch(y)
        error = float(setpoint) - float(y)
        pushing = (u >= self.u_max - self._tolerance and self.direction * error > 0) or (
            u <= self.u_min + self._tolerance and self.direction * error < 0
        )
        if not pushing:
            band = self.trim_band
            self.trim += self.trim_gain * min(max(error, -band), band)
            if self.trim_rest_gain and self._resting(float(y), float(setpoint)):
                self.trim += self.trim_rest_gain * error
        self.previous = (float(y), float(setpoint))
        self.hold(u)

    def _resting(self, y: float, setpoint: float) -> bool:
        """The loop at rest: ``y`` within the band of the last sample, the set-point held."""
        y_last, setpoint_last = self.previous
        return abs(y - y_last) <= self.trim_band and setpoint == setpoint_last

    def hold(self, u: float) -> None:
        """The model moved on an applied input ``u`` without a trustworthy ``y`` (a
        sensor fault): the trim stays."""
        self.x = self.a @ self.x + self.b[:, 0] * float(u)
        self.u_last = float(u)

    def rest(self, u: float, y: float) -> None:
        """The model at rest at input ``u``, ``x̂ = (I - A)⁻¹ B u``, with the plant at rest
        at ``y`` (the filtered mismatch settled at ``y - ŷ``); the trim stays."""
        identity = np.eye(self.a.shape[0])
        self.x = np.linalg.solve(identity - self.a, self.b[:, 0] * float(u))
        self.u_last = float(u)
        self.mismatch = float(y) - self.y_model
        self.previous = (math.nan, math.nan)


def mismatch_smoothing(time_constant: float) -> float:
    """The low-pass's weight on a new sample for a time constant of ``time_constant``
    samples (1 for 0: no filter)."""
    return 1.0 if time_constant == 0 else 1.0 - math.exp(-1.0 / time_constant)
