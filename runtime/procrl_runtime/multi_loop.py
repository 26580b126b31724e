"""The internal model of a plant of several loops (:class:`MultiLoopModel`): a
transfer-function matrix's state space (or an ODE plant's linearisation), a trim per
paired output and input, the anti-windup at the input bounds.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from procrl_runtime.linear_model import BOUND_TOLERANCE, mismatch_smoothing, prediction


class MultiLoopModel:
    """The internal-model structure of :class:`InternalModel` for a plant with several
    outputs and inputs, or a model linearised around an operating point (numpy, float64).

    The model runs in deviations from ``(u_ref, y_ref)``: ``x̂_{t+1} = A x̂_t + B (u_t -
    u_ref)``, ``ŷ_t = y_ref + C x̂_t + D (u_{t-1} - u_ref)``, from ``x̂ = 0`` and
    ``u_{-1} = u_ref``. Output ``i`` has its own trim, ``z_i += k_z clip(e_i, -b s_i,
    b s_i)`` with ``s_i`` its scale (``y_scale``), frozen while the input paired with it
    (``pairs``) sits at a bound and ``direction_i e_i`` pushes further. At a rest point
    with every input inside its bounds every trim is constant, so every ``e_i = 0``:
    offset-free whatever the pairing and the actor.

    Parameters
    ----------
    a, b, c, d : array-like
        The model, ``n_x × n_x``, ``n_x × n_u``, ``n_y × n_x``, ``n_y × n_u``; stable.
    trim_gain, trim_band : float
        As :class:`InternalModel`, per unit of each output's scale.
    u_min, u_max : list of float
        Actuator limits per input.
    pairs : list of (int, int)
        ``(output, input)``: the input whose bound freezes the output's trim.
    direction : list of {1, -1}
        Per output, the sign of its paired channel's static gain.
    y_scale, y_ref, u_ref : list of float
        Each output's scale, and the operating point of a linearised model.
    mismatch_filter : float >= 0
        As :class:`InternalModel`.
    predict : bool
        As :class:`InternalModel`, each output predicted over its paired channel's dead
        time (:attr:`horizon`; the column's 1 and 3 samples).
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
        u_min,
        u_max,
        pairs,
        direction,
        y_scale,
        y_ref,
        u_ref,
        mismatch_filter: float = 0.0,
        predict: bool = False,
    ) -> None:
        self.a, self.b, self.c, self.d = (
            np.atleast_2d(np.asarray(m, dtype=np.float64)) for m in (a, b, c, d)
        )
        n_x, n_u, n_y = self.a.shape[0], self.b.shape[1], self.c.shape[0]
        shapes = (self.a.shape, self.b.shape, self.c.shape, self.d.shape)
        if shapes != ((n_x, n_x), (n_x, n_u), (n_y, n_x), (n_y, n_u)):
            raise ValueError(f"an internal model's matrices do not fit together: {shapes}")
        self.pairs = [(int(i), int(j)) for i, j in pairs]
        if sorted(i for i, _ in self.pairs) != list(range(n_y)):
            raise ValueError(f"an internal model pairs every output once, got {self.pairs}")
        self.u_min, self.u_max = np.asarray(u_min, float), np.asarray(u_max, float)
        self.direction = np.asarray(direction, float)
        self.y_scale, self.y_ref = np.asarray(y_scale, float), np.asarray(y_ref, float)
        self.u_ref = np.asarray(u_ref, float)
        self.trim_gain, self.trim_band = float(trim_gain), float(trim_band)
        self.mismatch_filter = float(mismatch_filter)
        self.smoothing = mismatch_smoothing(self.mismatch_filter)
        self.paired_input = np.array([j for _, j in sorted(self.pairs)])
        self._tolerance = BOUND_TOLERANCE * (self.u_max - self.u_min)
        if not isinstance(predict, bool):
            raise ValueError(f"structure.predict must be true or false, got {predict!r}")
        self.predict = predict
        horizon, p, q = prediction(self.a, self.b, self.c, self.d, self.paired_input)
        self.horizon, self._prediction = horizon, (p, q)
        self.reset()

    def as_dict(self) -> dict[str, Any]:
        """What a controller file records (JSON-able)."""
        fields = {name: getattr(self, name).tolist() for name in _MULTI_LOOP_ARRAYS}
        return {
            "kind": "multi_loop_model",
            **fields,
            "pairs": [list(p) for p in self.pairs],
            "trim_gain": self.trim_gain,
            "trim_band": self.trim_band,
            "mismatch_filter": self.mismatch_filter,
            **({"predict": True} if self.predict else {}),
        }

    @classmethod
    def from_dict(cls, fields: Mapping[str, Any]) -> MultiLoopModel:
        return cls(**{k: v for k, v in fields.items() if k != "kind"})

    def reset(self) -> None:
        """Model at rest at its operating point, every trim zero."""
        self.x = np.zeros(self.a.shape[0])
        self.trim = np.zeros(self.c.shape[0])
        self.u_last = self.u_ref.copy()
        self.mismatch = np.zeros(self.c.shape[0])

    @property
    def y_model(self) -> np.ndarray:
        return self.y_ref + self.c @ self.x + self.d @ (self.u_last - self.u_ref)

    @property
    def y_predicted(self) -> np.ndarray:
        """``ŷ(t + h_i | t)`` of each output (:func:`prediction`)."""
        p, q = self._prediction
        return self.y_ref + p @ self.x + q @ (self.u_last - self.u_ref)

    def features(self, *, y, setpoint) -> tuple[np.ndarray, np.ndarray]:
        """``(ŷ_t, ê_t)`` per output for the measured ``y_t`` (with :attr:`predict`,
        ``(ŷ(t + h | t), ê_t - ŷ(t + h | t) + ŷ_t)``)."""
        y, setpoint = np.asarray(y, float), np.asarray(setpoint, float)
        y_model = self.y_model
        if not self.mismatch_filter:
            error = setpoint - y + self.trim
        else:
            mismatch = self.mismatch + self.smoothing * (y - y_model - self.mismatch)
            error = setpoint - y_model - mismatch + self.trim
        if not self.predict:
            return y_model, error
        shown = self.y_predicted
        return shown, error - (shown - y_model)

    def advance(self, *, y, setpoint, u) -> None:
        """After ``u_t`` (clipped) was applied for the sample that measured ``y_t``."""
        y, setpoint, u = (np.asarray(v, float) for v in (y, setpoint, u))
        if self.mismatch_filter:
            self.mismatch = self.mismatch + self.smoothing * (y - self.y_model - self.mismatch)
        error = setpoint - y
        paired = u[self.paired_input]
        pushing = (
            (paired >= self.u_max[self.paired_input] - self._tolerance[self.paired_input])
            & (self.direction * error > 0)
        ) | (
            (paired <= self.u_min[self.paired_input] + self._tolerance[self.paired_input])
            & (self.direction * error < 0)
        )
        band = self.trim_band * self.y_scale
        step = self.trim_gain * np.clip(error, -band, band)
        self.trim = np.where(pushing, self.trim, self.trim + step)
        self.hold(u)

    def hold(self, u) -> None:
        """The model moved on an applied input ``u``; the trim stays."""
        u = np.asarray(u, float)
        self.x = self.a @ self.x + self.b @ (u - self.u_ref)
        self.u_last = u.copy()

    def rest(self, u, y) -> None:
        """The model at rest at inputs ``u``, ``x̂ = (I - A)⁻¹ B (u - u_ref)``, with the
        plant at rest at ``y`` (the filtered mismatch settled at ``y - ŷ``); the trims stay."""
        u = np.asarray(u, float)
        identity = np.eye(self.a.shape[0])
        self.x = np.linalg.solve(identity - self.a, self.b @ (u - self.u_ref))
        self.u_last = u.copy()
        self.mismatch = np.asarray(y, float) - self.y_model


_MULTI_LOOP_ARRAYS = (
    "a",
    "b",
    "c",
    "d",
    "u_min",
    "u_max",
    "direction",
    "y_scale",
    "y_ref",
    "u_ref",
)
