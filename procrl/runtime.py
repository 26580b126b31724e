"""Run an exported controller (``python -m procrl.export``) with onnxruntime, without torch.

:class:`OnnxController` has the interface of :class:`procrl.rl.controller.Controller`
(``load``, ``reset``, ``step``) and rebuilds the same window and input history from the
ONNX file's metadata, so it returns the same inputs (to float32 rounding) for the same
measurements.

Beside the internal model, :class:`DriftMonitor` tells whether the model still matches
the plant, from the loop's own signals.

This module imports only the standard library, numpy and (when a controller is loaded)
onnxruntime, never torch nor another procrl module: copied alone onto a target, it runs
there with ``pip install numpy onnxruntime``.

Examples
--------
>>> ctrl = OnnxController.load("outputs/<run>")  # doctest: +SKIP
>>> ctrl.reset()                                  # doctest: +SKIP
>>> u = ctrl.step(y=0.0, setpoint=3.0)            # doctest: +SKIP
"""

from __future__ import annotations

import importlib
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

# What procrl.export writes and this module reads (kept here: procrl.files imports torch).
ONNX_FILE = "controller.onnx"  # the exported controller in a run directory
FORMAT = "procrl.onnx_controller"
# 4: the plant's units (procrl.operating_point); 3: several outputs and inputs
# (procrl.signals); 2 adds procrl.structure
VERSION = 4
READS = ("1", "2", "3", "4")
INPUT_WINDOW, INPUT_HISTORY, OUTPUT = "window", "u_history", "u"
PADDINGS = ("rest", "same")
# metadata_props of the ONNX model: every value a string (JSON where not plain text)
META_FORMAT = "procrl.format"
META_VERSION = "procrl.format_version"
META_DIMS = "procrl.dims"  # procrl.rl.networks.Dims as JSON
META_PADDING = "procrl.window_padding"  # "rest" or "same"
META_U_MIN, META_U_MAX = "procrl.u_min", "procrl.u_max"  # JSON numbers
META_NETWORK = "procrl.network"  # procrl.rl.networks.NetworkSpec as JSON (for the record)
META_PROCRL = "procrl.version"  # the procrl that exported it
META_RUN = "procrl.source_run"  # the run directory it came from
META_CONTROLLER = "procrl.source_controller"  # the controller file's name in it
META_SHA256 = "procrl.source_sha256"  # of that controller file
META_TRAINING = "procrl.training"  # the controller file's metadata (frames, returns)
META_SETPOINT_RANGE = "procrl.setpoint_range"  # JSON [low, high] of the training set-points
META_PI = "procrl.pi"  # JSON {"kp", "ki"}: the PI tuned on the training plant
META_PLANT = "procrl.plant"  # JSON of the run's plant config (for the record)
META_STRUCTURE = "procrl.structure"  # JSON of the internal model's as_dict(), absent: none
META_SIGNALS = "procrl.signals"  # JSON {"y", "y_aux", "u"}: the plant's names (several loops)
# JSON of OperatingPoint.as_dict(): the plant's units the controller speaks; absent: deviations
META_OPERATING_POINT = "procrl.operating_point"
INSTALL_HINT = "pip install 'procrl[deploy]' (or: pip install numpy onnxruntime)"
BOUND_TOLERANCE = 1e-6  # an input this close to a bound [actuator spans] sits at it
# An absolute actor taking over a loop (resume) writes first the input the plant holds,
# then hands over to its own output with the difference decaying over this many
# samples (e^{-k/T}): a DCS's output tracking on the switch to automatic.
TRACKING_SAMPLES = 10.0


class OperatingPoint:
    """The operating point a plant's model is written around, and the units of its
    signals: a controller with one speaks the plant's units at its interface.

    The model, the window, the networks and the internal model work in deviations from
    the operating point; ``step`` takes the measured output and the set-point in the
    plant's units (``y``, ``setpoint``: PV and SP) and returns the input in the plant's
    units (``u``: OP), ``u = u_op + u_deviation``.

    Parameters
    ----------
    u, y : float
        The input and output at the operating point [u unit], [y unit].
    u_name, y_name : str
        The signals' names (the record's columns or tags, e.g. ``FIC101.OP``).
    u_unit, y_unit, time_unit : str
        Their units ("" where unknown).

    Examples
    --------
    >>> point = OperatingPoint(u=40.0, y=60.0, u_unit="%", y_unit="m3/h")
    >>> point.deviation(y=62.0, setpoint=62.5)
    (2.0, 2.5)
    >>> point.plant_u(-1.5)
    38.5
    """

    # a plain class, not a dataclass: this module also runs loaded from its file alone
    FIELDS = ("u", "y", "u_name", "y_name", "u_unit", "y_unit", "time_unit")
    __slots__ = FIELDS

    def __init__(
        self,
        u: float = 0.0,
        y: float = 0.0,
        u_name: str = "u",
        y_name: str = "y",
        u_unit: str = "",
        y_unit: str = "",
        time_unit: str = "",
    ) -> None:
        for name, value in (("u", u), ("y", y)):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"operating_point.{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"operating_point.{name} must be finite, got {value!r}")
        texts = (u_name, y_name, u_unit, y_unit, time_unit)
        for name, value in zip(self.FIELDS[2:], texts, strict=True):
            if not isinstance(value, str):
                raise ValueError(f"operating_point.{name} must be text, got {value!r}")
        for name, value in zip(self.FIELDS, (float(u), float(y), *texts), strict=True):
            object.__setattr__(self, name, value)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("an OperatingPoint does not change: make another")

    def __reduce__(self):  # copies and pickles through __init__ (the attributes are fixed)
        return (OperatingPoint, tuple(self.as_dict().values()))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, OperatingPoint) and self.as_dict() == other.as_dict()

    def __hash__(self) -> int:
        return hash(tuple(self.as_dict().values()))

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={v!r}" for k, v in self.as_dict().items())
        return f"OperatingPoint({fields})"

    @classmethod
    def from_dict(cls, fields: Mapping[str, Any] | None) -> OperatingPoint | None:
        """The point of a plant file, controller file or ONNX metadata (None: none)."""
        if fields is None:
            return None
        unknown = sorted(set(fields) - set(cls.FIELDS))
        if unknown:
            raise ValueError(
                f"operating_point has keys {unknown} this procrl does not know "
                f"(it takes {list(cls.FIELDS)})"
            )
        return cls(**dict(fields))

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.FIELDS}

    def deviation(self, *, y, setpoint):
        """``(y - y_op, setpoint - y_op)``: the measured sample as the model sees it."""
        return y - self.y, setpoint - self.y

    def plant_u(self, u):
        """``u_op + u``: the input in the plant's units."""
        return u + self.u

    def label(self, signal: str) -> str:
        """``"FIC101.PV [m3/h]"``: a signal's name with its unit, for tables and figures."""
        name, unit = (self.y_name, self.y_unit) if signal == "y" else (self.u_name, self.u_unit)
        return f"{name} [{unit}]" if unit else name


def operating_point_of(controller: Any) -> OperatingPoint | None:
    """The operating point a controller speaks (None: it works in deviations)."""
    return getattr(controller, "operating_point", None)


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


def rk4(rhs, x, u, dt: float, substeps: int, **params):
    """``x`` after ``dt``, ``substeps`` classical Runge-Kutta steps with ``u`` (and the
    keyword ``params`` of ``rhs``) held: arithmetic alone, so one definition steps a torch
    batch (the env, the internal model in training) and a numpy state (this runtime)."""
    h = dt / substeps
    for _ in range(substeps):
        k1 = rhs(x, u, **params)
        k2 = rhs(x + 0.5 * h * k1, u, **params)
        k3 = rhs(x + 0.5 * h * k2, u, **params)
        k4 = rhs(x + h * k3, u, **params)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def function_path(function) -> str:
    """``module:name`` of a module-level function, as an :class:`ODEModel` records it."""
    return f"{function.__module__}:{function.__qualname__}"


def import_function(path: str):
    """The function ``module:name`` names (the right-hand side of an :class:`ODEModel`);
    an error that says how to make it importable if it is not."""
    module_name, _, name = str(path).partition(":")
    try:
        function = getattr(importlib.import_module(module_name), name)
    except (ImportError, AttributeError, ValueError) as error:
        raise ValueError(
            f"this controller's internal model integrates the right-hand side {path!r}, "
            f"which cannot be imported here ({error}): install the package that holds it "
            "(pip install procrl), or copy its module onto the Python path"
        ) from None
    if not callable(function):
        raise ValueError(f"{path!r} is not a function f(x, u)")
    return function


class ODEModel(MultiLoopModel):
    """The internal-model structure with the plant's own nonlinear right-hand side as
    the model (numpy, float64): ``x̂`` is the process state in its own units, moved by
    ``substeps`` RK4 steps a sample under the applied input, and ``ŷ`` its tracked
    states. The trims and the anti-windup are :class:`MultiLoopModel`'s.

    The right-hand side is recorded by name (``module:function``) with its nominal
    parameters, and imported when the model is built: it must take numpy arrays as well
    as torch tensors (``procrl.plant.cstr`` shows how), and be importable where the
    controller runs.

    Parameters
    ----------
    rhs : str
        ``module:function`` of ``f(x, u, **parameters) -> dx/dt``.
    parameters : dict
        The right-hand side's nominal keyword parameters.
    x_start : list of float
        The state the model starts from (the plant's start: the steady state of ``u_ref``).
    tracked : list of int
        The indices of the tracked states in ``x``.
    sample_time : float
        The sampling period [the time unit of ``f``].
    substeps : int
        RK4 steps per sample.
    **loops
        :class:`MultiLoopModel`'s ``trim_gain``, ``trim_band``, ``u_min``, ``u_max``,
        ``pairs``, ``direction``, ``y_scale``, ``u_ref``, ``mismatch_filter`` (its
        ``y_ref``: the tracked states of ``x_start``).
    aux : list of int
        The indices in ``x`` of the measured states without a set-point (``y_aux``).
    model_aux : bool
        The window's ``y_aux`` features are the model's (``x̂[aux]``), not the measured
        ones: on the nominal plant the same, under an unmeasured load the actor rests
        where the model does, so its rest map is the one it learnt.
    """

    def __init__(
        self,
        *,
        rhs: str,
        parameters: Mapping[str, float],
        x_start,
        tracked,
        sample_time: float,
        substeps: int,
        aux=(),
        model_aux: bool = False,
        **loops: Any,
    ) -> None:
        self.rhs, self.parameters = str(rhs), {k: float(v) for k, v in parameters.items()}
        self.aux, self.model_aux = np.asarray(aux, dtype=int), bool(model_aux)
        self._function = import_function(self.rhs)
        self.x_start = np.asarray(x_start, dtype=np.float64)
        self.tracked = np.asarray(tracked, dtype=int)
        self.sample_time, self.substeps = float(sample_time), int(substeps)
        n_x, n_u, n_y = self.x_start.size, len(loops["u_ref"]), self.tracked.size
        # MultiLoopModel's checks and trims (``loops``: its keywords but the matrices and
        # y_ref), on a linear stand-in of the right shapes
        shapes = ((n_x, n_x), (n_x, n_u), (n_y, n_x), (n_y, n_u))
        a, b, c, d = (np.zeros(shape) for shape in shapes)
        super().__init__(a=a, b=b, c=c, d=d, y_ref=self.x_start[self.tracked], **loops)
        # an ODE plant acts on its input at once: no input is in flight, nothing to carry
        # the state over, and the prediction is the model's output now
        self.horizon = [0] * n_y

    def as_dict(self) -> dict[str, Any]:
        """What a controller file records (JSON-able)."""
        return {
            "kind": "ode_model",
            "rhs": self.rhs,
            "parameters": dict(self.parameters),
            "x_start": self.x_start.tolist(),
            "tracked": self.tracked.tolist(),
            "aux": self.aux.tolist(),
            **({"model_aux": True} if self.model_aux else {}),
            "sample_time": self.sample_time,
            "substeps": self.substeps,
            **{name: getattr(self, name).tolist() for name in _ODE_ARRAYS},
            "pairs": [list(p) for p in self.pairs],
            "trim_gain": self.trim_gain,
            "trim_band": self.trim_band,
            "mismatch_filter": self.mismatch_filter,
            **({"predict": True} if self.predict else {}),
        }

    def reset(self) -> None:
        """Model at its start state under ``u_ref``, every trim zero."""
        super().reset()
        self.x = self.x_start.copy()

    @property
    def y_model(self) -> np.ndarray:
        return self.x[self.tracked]

    @property
    def y_predicted(self) -> np.ndarray:
        return self.y_model

    @property
    def aux_model(self) -> np.ndarray:
        """The model's measured states without a set-point, ``x̂[aux]``."""
        return self.x[self.aux]

    def step_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The model's state one sample after ``x`` under the held input ``u``."""
        return rk4(
            self._function,
            x,
            np.asarray(u, float),
            self.sample_time,
            self.substeps,
            **self.parameters,
        )

    def hold(self, u) -> None:
        """The model moved on an applied input ``u``; the trim stays."""
        u = np.asarray(u, float)
        self.x = self.step_state(self.x, u)
        self.u_last = u.copy()

    def rest(self, u, y) -> None:
        """The model at its steady state under ``u`` (Newton's method from the present
        state, on the sampled map), with the plant at rest at ``y``; the trims stay."""
        u = np.asarray(u, float)
        x = self.x.copy()
        for _ in range(50):
            residual = self.step_state(x, u) - x
            if np.all(np.abs(residual) <= 1e-10 * (1 + np.abs(x))):
                break
            jacobian = np.empty((x.size, x.size))
            for k in range(x.size):
                h = 1e-6 * max(1.0, abs(x[k]))
                shifted = x.copy()
                shifted[k] += h
                jacobian[:, k] = (self.step_state(shifted, u) - shifted - residual) / h
            x = x - np.linalg.solve(jacobian, residual)
        self.x = x
        self.u_last = u.copy()
        self.mismatch = np.asarray(y, float) - self.y_model


_ODE_ARRAYS = ("u_min", "u_max", "direction", "y_scale", "u_ref")


def model_features(model: InternalModel | MultiLoopModel | Mapping | None) -> int:
    """Features per sample the internal model adds beyond ``(ŷ, ê)`` per output: 1 with
    the mismatch channel (a model, or its recorded dict), else 0."""
    if isinstance(model, Mapping):
        return int(bool(model.get("mismatch_channel", False)))
    return int(bool(getattr(model, "mismatch_channel", False)))


def model_from_dict(fields: Mapping[str, Any]) -> InternalModel | MultiLoopModel:
    """The internal model a controller file or an exported model records (``kind``
    tells which class)."""
    if fields.get("kind") == "multi_loop_model":
        return MultiLoopModel.from_dict(fields)
    if fields.get("kind") == "ode_model":
        return ODEModel.from_dict(fields)
    return InternalModel.from_dict(fields)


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


def mismatch_smoothing(time_constant: float) -> float:
    """The low-pass's weight on a new sample for a time constant of ``time_constant``
    samples (1 for 0: no filter)."""
    return 1.0 if time_constant == 0 else 1.0 - math.exp(-1.0 / time_constant)


class StateWindow:
    """The RL state the actor reads, one sample at a time, in the float32 arrays the
    network takes: ``window [1, d_y + 1, n_features]``, the features of each sample
    oldest first, and ``u_history [1, d_a, n_u]``, ``u_{t-d_a} … u_{t-1}``.

    A sample's features are ``(y, sp - y)`` for one loop (or the internal model's
    ``(ŷ, ê)``); for several outputs ``(y_1 … y_n, e_1 … e_n)`` then the measured
    outputs without a set-point (``y_aux``). Before the first sample the window holds
    zeros (``padding="rest"``) or that sample repeated (``"same"``), the past inputs the
    start's (zero, or an ODE plant's ``u0``). The methods take numbers for one loop and
    arrays for several.

    Training builds this state with TorchRL transforms (``procrl.plant.transforms``),
    which a target without torch cannot run: hence this numpy form, stepped by
    :class:`procrl.rl.controller.Controller` and :class:`OnnxController`. The arrays
    change in place (an ONNX I/O binding holds their memory).
    """

    def __init__(
        self,
        window: int,
        d_a: int,
        padding: str,
        *,
        n_features: int = 2,
        n_u: int = 1,
        u_start: float | tuple[float, ...] = 0.0,
    ) -> None:
        if padding not in PADDINGS:
            raise ValueError(f"window_padding must be one of {PADDINGS}, got {padding!r}")
        self.padding = padding
        self.window = np.zeros((1, window, n_features), dtype=np.float32)
        self.u_history = np.zeros((1, d_a, n_u), dtype=np.float32)
        # the inputs before the start: at rest at zero, or at an ODE plant's u0
        self.u_start = np.broadcast_to(np.asarray(u_start, dtype=np.float32), (n_u,)).copy()
        self.reset()

    def reset(self) -> None:
        """Before an episode's first sample: no window yet, past inputs at the start's."""
        self._started = False
        self.u_history[:] = self.u_start

    @staticmethod
    def features(y, setpoint, model=None, y_aux=None):
        """One sample's features in float64 (rounded to float32 when stored, as
        torch.tensor): a ``(float, float)`` for one loop, an array for several."""
        if np.ndim(y) == 0 and y_aux is None:
            if model is None:
                return float(y), float(setpoint) - float(y)
            return model.features(y=y, setpoint=setpoint)
        y, setpoint = np.asarray(y, dtype=np.float64), np.asarray(setpoint, dtype=np.float64)
        first, second = (
            (y, setpoint - y) if model is None else model.features(y=y, setpoint=setpoint)
        )
        aux = [] if y_aux is None else [np.asarray(y_aux, dtype=np.float64)]
        if aux and getattr(model, "model_aux", False):  # the model's, not the measured
            aux = [model.aux_model]
        return np.concatenate([first, second, *aux])

    def push(self, *, y, setpoint, model=None, y_aux=None) -> None:
        """Add the sample of ``y_t`` and ``sp_t`` (and ``y_aux``), dropping the oldest."""
        sample = self.features(y, setpoint, model, y_aux)
        window = self.window[0]
        if not self._started:
            window[:] = 0.0 if self.padding == "rest" else sample
            self._started = True
        else:
            window[:-1] = window[1:]
        window[-1] = sample

    def record(self, u) -> None:
        """Add the input(s) ``u_t`` applied (clipped) for the last pushed sample."""
        history = self.u_history[0]
        if history.shape[0]:
            history[:-1] = history[1:]
            history[-1] = u

    def resume(self, *, y, setpoint, u, model=None, y_aux=None) -> None:
        """The loop held at ``y`` by ``u``: every sample in the window this one, every
        past input ``u``."""
        self.window[0][:] = self.features(y, setpoint, model, y_aux)
        self._started = True
        self.u_history[:] = u


# --- the drift monitor ------------------------------------------------------------------

DRIFT_WINDOW = 20  # samples averaged for each level [samples]
DRIFT_GAIN_TOLERANCE = 0.1  # |K / K̂ - 1| below this is not drift (training families: ±5 %)
DRIFT_SIGNIFICANCE = 23.93  # χ²(1) at 1 - 1e-6: the pooled estimate's z² must exceed it
DRIFT_AGREEMENT = 10.83  # χ²(1) at 0.999: two responses agree below it
DRIFT_SETTLED = 0.1  # the model output at rest: moved under this share of its change over a window
DRIFT_NOISE_SAMPLES = 500  # the mismatch changes the robust noise estimate reads
DRIFT_MAD_TO_STD = 1.4826  # σ of a normal variable per median absolute deviation


def settling_samples(model: Any) -> int:
    """Samples a linear internal model needs to rest after its input moves: its
    longest dead time, one sample, and three of its slowest time constants."""
    a = np.atleast_2d(np.asarray(model.a, dtype=float))
    radius = float(np.max(np.abs(np.linalg.eigvals(a)))) if a.size else 0.0
    slowest = -1.0 / math.log(radius) if 0.0 < radius < 1.0 else 0.0
    return int(max(np.atleast_1d(model.horizon))) + 1 + math.ceil(3.0 * slowest)


def monitor_for(model: Any, noise_std: float | Any = 0.0) -> DriftMonitor | None:
    """The drift monitor of a controller's internal model: None for the actor alone and
    for a nonlinear model (an ODE's settling is not read from a matrix; not monitored)."""
    if model is None or hasattr(model, "rhs"):
        return None
    return DriftMonitor.for_model(model, noise_std=noise_std)


class _Ring:
    """The last ``size`` rows of ``n`` values, with their sum kept as they come (numpy:
    a deque of arrays would cost a conversion every sample)."""

    def __init__(self, size: int, n: int, *, keep_sum: bool = True) -> None:
        self.rows = np.zeros((size, n))
        self.total = np.zeros(n)
        self.size, self.count, self.next, self.keep_sum = size, 0, 0, keep_sum

    def __len__(self) -> int:
        return self.count

    def clear(self) -> None:
        self.rows[:] = 0.0
        self.total[:] = 0.0
        self.count, self.next = 0, 0

    def append(self, row: np.ndarray) -> None:
        if self.keep_sum:
            self.total += row - self.rows[self.next]
        self.rows[self.next] = row
        self.next = (self.next + 1) % self.size
        if self.count < self.size:
            self.count += 1
        if self.keep_sum and self.next == 0:  # the sum afresh once a turn: no rounding kept
            self.total = self.rows.sum(axis=0)

    @property
    def last(self) -> np.ndarray:
        return self.rows[self.next - 1]

    @property
    def first(self) -> np.ndarray:
        """The oldest row held."""
        return self.rows[self.next if self.count == self.size else 0]

    def mean_but_first(self) -> np.ndarray:
        """The mean of every row held but the oldest (of all when not yet full)."""
        if self.count < self.size:
            return self.total / max(self.count, 1)
        return (self.total - self.first) / (self.size - 1)

    def values(self) -> np.ndarray:
        return self.rows[: self.count] if self.count < self.size else self.rows


class _Response:
    """One set-point change's experiment, per output: the levels before it, and
    the estimate once the model's output has come to rest after it."""

    def __init__(self, m_before: np.ndarray, y_before: np.ndarray, start: int) -> None:
        self.m_before, self.y_before, self.start = m_before, y_before, start
        self.theta = np.full(m_before.shape, np.nan)
        self.variance = np.full(m_before.shape, np.nan)
        self.measured_at = -1


class DriftMonitor:
    """Whether the internal model still matches the plant, from the loop's own signals
    (nothing here changes the input the controller writes).

    What it tests
        The internal model's mismatch ``m_t = y_t - ŷ_t`` holds the plant's disturbances
        and noise, and, where the model is wrong, the part of the plant's response to the
        input that the model gets wrong. A constant disturbance or a load step moves ``m``
        by itself; a model error moves it **with the model's output**, every time the input
        moves it. So the monitor takes each set-point change, the loop's exogenous
        excitation, as one experiment: the mismatch's level change from rest before the
        change to rest after it, against the model output's level change over the same
        interval,

            θ_k = (m̄⁺ - m̄⁻) / (ŷ⁺ - ŷ⁻),

        each level the mean over the last ``window`` samples (``θ = K / K̂ - 1`` for a gain
        error: the plant's static gain against the model's). With white measurement noise
        of std σ, ``var θ_k = 2 σ² / (window (ŷ⁺ - ŷ⁻)²)``. A load or output step that
        falls inside one response shifts that response's ``θ_k`` by its own size; a model
        error shifts every response's by the same ``θ``. The model is flagged as drifted
        when the last two responses agree (``(θ_k - θ_{k-1})² / (v_k + v_{k-1})`` under the
        99.9 % point of χ²(1)), their pooled estimate ``θ̄`` is significant (``θ̄² / v̄``
        over the 1 - 10⁻⁶ point, :data:`DRIFT_SIGNIFICANCE`) and it matters (``|θ̄|`` over
        ``gain_tolerance``). It matches again at the first response whose own ``θ_k`` lies
        within the tolerance.

        σ is the larger of the noise the controller was trained or identified with and a
        robust estimate from the loop (the median absolute change of ``m``, over the last
        :data:`DRIFT_NOISE_SAMPLES` samples): a noisier loop than the file says widens the test
        instead of raising alarms.

    What it does not see
        A change of dead time or time constant alone leaves the static gain as it was:
        the level test does not flag it (``docs/deploy.md``). Without set-point changes
        there is no experiment and the statistic stays where it was.

    Parameters
    ----------
    n_y : int
        Tracked outputs; each is tested on its own, a set-point change of any of them
        starting an experiment for all.
    settle : int >= 1
        Samples after a set-point change before the response may be at rest
        (:func:`settling_samples` of the model).
    noise_std : float or sequence, >= 0
        The measurement noise's std the controller was trained or identified with, per
        output (0: estimated from the loop alone).
    window : int >= 2
        Samples averaged for each level.
    gain_tolerance : float > 0
        The smallest relative gain error flagged.
    """

    def __init__(
        self,
        *,
        n_y: int = 1,
        settle: int,
        noise_std: float | Any = 0.0,
        window: int = DRIFT_WINDOW,
        gain_tolerance: float = DRIFT_GAIN_TOLERANCE,
    ) -> None:
        if not (isinstance(settle, int) and settle >= 1):
            raise ValueError(f"drift monitor: settle must be a whole number >= 1, got {settle!r}")
        if not (isinstance(window, int) and window >= 2):
            raise ValueError(f"drift monitor: window must be a whole number >= 2, got {window!r}")
        if not gain_tolerance > 0:
            raise ValueError(f"drift monitor: gain_tolerance must be > 0, got {gain_tolerance!r}")
        noise = np.broadcast_to(np.asarray(noise_std, dtype=float), (n_y,)).copy()
        if not np.all(np.isfinite(noise) & (noise >= 0)):
            raise ValueError(f"drift monitor: noise_std must be >= 0, got {noise_std!r}")
        self.n_y, self.settle, self.window = n_y, settle, window
        self.noise_std, self.gain_tolerance = noise, float(gain_tolerance)
        self.reset()

    @classmethod
    def for_model(cls, model: Any, noise_std: float | Any = 0.0, **options) -> DriftMonitor:
        """The monitor of an internal model (``InternalModel``, ``MultiLoopModel``)."""
        n_y = int(np.size(model.y_model))
        return cls(n_y=n_y, settle=settling_samples(model), noise_std=noise_std, **options)

    def reset(self) -> None:
        """No history: the next sample is the first of the loop."""
        # (m_t, ŷ_t) of the last window + 1 samples, and m_t - m_{t-1} of the last 500
        self._levels_ring = _Ring(self.window + 1, 2 * self.n_y)
        self._changes = _Ring(DRIFT_NOISE_SAMPLES, self.n_y, keep_sum=False)
        self._sigma, self._sigma_at = self.noise_std, -1
        self._setpoint: np.ndarray | None = None
        self._current: _Response | None = None
        self._previous: _Response | None = None
        self._t = 0
        self.statistic = np.zeros(self.n_y)  # the pooled z² (0: no two responses yet)
        self.estimate = np.full(self.n_y, np.nan)  # the pooled θ̄, K / K̂ - 1
        self.drifted = np.zeros(self.n_y, dtype=bool)
        self.flagged = False  # any output's model flagged: drifted.any()

    def gap(self) -> None:
        """The internal model restarted (the loop resumed after samples whose inputs it
        did not follow: manual mode, a write that failed): the response under way and
        the levels are dropped; the last measured response and the flag stay. A sample
        without a trustworthy ``y`` is simply not given to :meth:`update`."""
        self._levels_ring.clear()
        self._setpoint, self._current = None, None

    def update(self, *, y, y_model, setpoint) -> bool:
        """One sample of the loop: the measured ``y_t``, the model's ``ŷ_t`` and the
        set-point ``sp_t`` (numbers, or arrays of ``n_y``). Returns whether any output's
        model is flagged as drifted after it."""
        # a few numpy calls a sample: on arrays of one or two values each costs more than
        # the arithmetic (the whole update stays within a fraction of the actor's step)
        y = np.asarray(y, dtype=float).reshape(-1)
        y_model = np.asarray(y_model, dtype=float).reshape(-1)
        setpoint = np.asarray(setpoint, dtype=float).reshape(-1)
        if not math.isfinite(float(y.sum() + y_model.sum())):
            return self.flagged  # a sample the loop did not trust
        mismatch = y - y_model
        ring = self._levels_ring
        if ring.count:
            self._changes.append(mismatch - ring.last[: self.n_y])
        if self._setpoint is not None and (setpoint != self._setpoint).any():
            self._start_response()
        self._setpoint = setpoint
        ring.append(np.concatenate((mismatch, y_model)))
        self._t += 1
        if self._current is not None:
            self._measure(self._current)
        return self.flagged

    def _model_output(self, *, last: bool) -> np.ndarray:
        """``ŷ`` of the newest sample held, or of the oldest."""
        ring = self._levels_ring
        return (ring.last if last else ring.first)[self.n_y :]

    def _levels(self) -> tuple[np.ndarray, np.ndarray]:
        """The means of ``m`` and ``ŷ`` over the last :attr:`window` samples."""
        means = self._levels_ring.mean_but_first()
        return means[: self.n_y], means[self.n_y :]

    def _start_response(self) -> None:
        if self._current is not None and np.any(np.isfinite(self._current.theta)):
            self._previous = self._current  # a response measured at rest
        resting = self._levels_ring.count >= self.window and self._at_rest(self._previous_move())
        if not resting:
            self._current = None  # the loop was still moving: no baseline
            return
        m_before, y_before = self._levels()
        self._current = _Response(m_before, y_before, self._t)

    def _previous_move(self) -> np.ndarray:
        """The model output's last move, what :meth:`_at_rest` measures rest against."""
        if self._previous is None:
            return np.zeros(self.n_y)
        return self._model_output(last=True) - self._previous.y_before

    def _at_rest(self, move: np.ndarray) -> bool:
        moving = np.abs(self._model_output(last=True) - self._model_output(last=False))
        return bool(np.all(moving <= DRIFT_SETTLED * np.abs(move) + 4 * self._level_std()))

    def _noise(self) -> np.ndarray:
        """σ per output: the given one, or the loop's own where that is larger (read
        again every 100 samples: a median is too dear for every sample)."""
        if len(self._changes) < 2 * self.window:
            return self.noise_std
        if self._t - self._sigma_at >= DRIFT_NOISE_SAMPLES // 5:
            changes = self._changes.values()
            spread = np.median(np.abs(changes - np.median(changes, axis=0)), axis=0)
            self._sigma = np.maximum(self.noise_std, DRIFT_MAD_TO_STD * spread / math.sqrt(2.0))
            self._sigma_at = self._t
        return self._sigma

    def _level_std(self) -> np.ndarray:
        return self._noise() * math.sqrt(2.0 / self.window)

    def _measure(self, response: _Response) -> None:
        if self._t - response.start < max(self.settle, self.window):
            return
        if self._t - response.measured_at < self.window:
            return  # measured at rest: read again once the levels have moved on a window
        m_after, y_after = self._levels()
        move = y_after - response.y_before
        level_std = self._level_std()
        at_rest = (
            np.abs(self._model_output(last=True) - self._model_output(last=False))
            <= DRIFT_SETTLED * np.abs(move) + 4 * level_std
        )
        # a move within the levels' noise tells nothing about the gain
        informative = at_rest & (np.abs(move) > 10 * level_std) & (np.abs(move) > 0)
        if not informative.any():
            return
        safe = np.where(informative, move, 1.0)
        # an output still settling, or moved by a disturbance, keeps its last estimate
        theta = np.where(informative, (m_after - response.m_before) / safe, response.theta)
        variance = np.where(informative, 2 * level_std**2 / safe**2 + 1e-300, response.variance)
        response.theta, response.variance = theta, variance
        response.measured_at = self._t
        self._judge(theta, variance)

    def _judge(self, theta: np.ndarray, variance: np.ndarray) -> None:
        known = np.isfinite(theta)
        matches = known & (np.abs(theta) < self.gain_tolerance)
        self.drifted = self.drifted & ~matches
        self.flagged = bool(self.drifted.any())
        if self._previous is None:
            return
        before, v_before = self._previous.theta, self._previous.variance
        pair = known & np.isfinite(before)
        with np.errstate(invalid="ignore", divide="ignore"):
            agree = (theta - before) ** 2 / (variance + v_before) < DRIFT_AGREEMENT
            pooled_v = 1.0 / (1.0 / variance + 1.0 / v_before)
            pooled = pooled_v * (theta / variance + before / v_before)
            z2 = pooled**2 / pooled_v
        self.statistic = np.where(pair & agree, z2, 0.0)
        self.estimate = np.where(pair & agree, pooled, np.nan)
        flagged = pair & agree & (z2 > DRIFT_SIGNIFICANCE) & (np.abs(pooled) > self.gain_tolerance)
        self.drifted = self.drifted | flagged
        self.flagged = bool(self.drifted.any())


def checked_sample(who: str, n_features: int, y, setpoint, y_aux=None):
    """``(y, setpoint, y_aux)`` of one sample of a controller with several outputs or
    inputs as float64 arrays, checked: sizes that fit ``n_features`` (2 per tracked
    output, one per ``y_aux``) and finite values; a ``ValueError`` naming them if not."""
    y = np.atleast_1d(np.asarray(y, dtype=np.float64))
    setpoint = np.atleast_1d(np.asarray(setpoint, dtype=np.float64))
    aux = np.zeros(0) if y_aux is None else np.atleast_1d(np.asarray(y_aux, dtype=np.float64))
    if y.shape != setpoint.shape or y.ndim != 1 or aux.size != n_features - 2 * y.size:
        raise ValueError(
            f"{who}: this controller reads {n_features} features a sample, 2 per tracked "
            f"output and one per y_aux; got {y.size} y, {setpoint.size} setpoint and "
            f"{aux.size} y_aux values"
        )
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(setpoint)) and np.all(np.isfinite(aux))):
        raise ValueError(
            f"{who} needs finite numbers, got y={y.tolist()}, setpoint={setpoint.tolist()}"
            + (f", y_aux={aux.tolist()}" if aux.size else "")
        )
    return y, setpoint, (aux if y_aux is not None else None)


class OnnxController:
    """An exported actor with the window and input history that training built for it.

    Use :meth:`load`; ``reset()`` before each episode, then one ``step`` per sample.
    A controller of one loop takes and returns numbers; one of several outputs or
    inputs (``vector``) arrays, as :class:`procrl.rl.controller.Controller`.

    Parameters
    ----------
    session : onnxruntime.InferenceSession
        The exported graph: ``window [1, d_y + 1, n_features]`` (and ``u_history [1,
        d_a, n_u]`` when ``d_a > 0``) → ``u [1, n_u]``, all float32.
    dims : mapping
        The fields of ``procrl.rl.networks.Dims`` (``window``, ``d_a``, ``u_min``, ``u_max``, …).
    window_padding : {"rest", "same"}
        What the window holds before the first sample: zeros, or that sample repeated.
    metadata : mapping, optional
        The file's metadata (every ``metadata_props`` entry), kept as :attr:`metadata`.
    model : InternalModel or MultiLoopModel, optional
        The internal-model structure the controller was trained in (``procrl.structure``
        in the metadata): the window then holds ``(ŷ, ê)`` instead of ``(y, sp - y)``.
    operating_point : OperatingPoint, optional
        The plant's operating point and units (``procrl.operating_point``): ``step``,
        ``resume``, ``hold``, ``clip``, ``u_min``/``u_max``, ``setpoint_range`` and
        ``tuned_pi`` then speak the plant's units; the graph runs in deviations.
    """

    def __init__(
        self,
        session: Any,
        dims: Mapping[str, Any],
        window_padding: str,
        metadata: Mapping[str, str] | None = None,
        model: InternalModel | MultiLoopModel | None = None,
        operating_point: OperatingPoint | None = None,
    ) -> None:
        self.n_features, self.n_u = int(dims.get("n_features", 2)), int(dims.get("n_u", 1))
        self.vector = self.n_u > 1 or self.n_features - model_features(model) > 2
        self.state = StateWindow(
            int(dims["window"]),
            int(dims["d_a"]),
            window_padding,
            n_features=self.n_features,
            n_u=self.n_u,
            u_start=dims.get("u_start", 0.0),
        )
        self.session = session
        self.dims = dict(dims)
        self.window_padding = window_padding
        self.metadata = dict(metadata or {})
        self.model = model
        # whether the model still matches the plant (DriftMonitor); control does not read it
        training = _json(self.metadata.get(META_TRAINING)) or {}
        self.drift = monitor_for(model, training.get("noise_std", 0.0))
        if operating_point is not None and self.vector:
            raise ValueError(
                "an operating point is a one-loop controller's: this one has "
                f"{self.n_u} input(s) and {self.n_features} features a sample"
            )
        self.operating_point = operating_point
        self._point = operating_point or OperatingPoint()  # zeros: deviations are the units
        if self.vector:  # one bound per input
            low = np.broadcast_to(np.asarray(dims["u_min"], float), (self.n_u,)).copy()
            high = np.broadcast_to(np.asarray(dims["u_max"], float), (self.n_u,)).copy()
        else:
            low, high = float(dims["u_min"]), float(dims["u_max"])
        # the torch controller clamps its float32 output with bounds cast to float32
        self._bounds = np.float32(low), np.float32(high)
        self._deviation_bounds = low, high
        # the actuator's limits in the plant's units
        self.u_min, self.u_max = self._point.plant_u(low), self._point.plant_u(high)
        network = _json(self.metadata.get(META_NETWORK)) or {}
        # a velocity actor moves from the held input by itself; an absolute one is tracked
        self.tracks = network.get("actor", "absolute") == "absolute"
        self._decay = math.exp(-1.0 / TRACKING_SAMPLES)
        self._held = None  # the input to write at the first step after a resume
        self._bump = None  # held input minus the actor's, decaying; None: not tracking
        # The graph reads the state's arrays and writes u in place (an I/O binding: no
        # copies, no feed dict per call).
        self._u_array = np.zeros((1, self.n_u), dtype=np.float32)
        self._binding = _bind(session, self.state.window, self.state.u_history, self._u_array)
        self.reset()

    @property
    def d_y(self) -> int:
        return self.state.window.shape[1] - 1

    @property
    def d_a(self) -> int:
        return self.state.u_history.shape[1]

    @property
    def signals(self) -> dict[str, list[str]]:
        """The names of the tracked outputs (``y``), of the measured outputs without a
        set-point (``y_aux``) and of the inputs (``u``), in the order ``step`` takes and
        returns them (the plant's labels, from the run's config)."""
        value = _json(self.metadata.get(META_SIGNALS))
        if value is not None:
            return {k: [str(n) for n in value[k]] for k in ("y", "y_aux", "u")}
        return {"y": ["y"], "y_aux": [], "u": ["u"]}  # one loop (no names recorded)

    def reset(self) -> None:
        """Plant at rest: history cleared, past inputs the start's (the model at rest, no
        trim)."""
        self.state.reset()
        self._held, self._bump = None, None
        if self.model is not None:
            self.model.reset()
        if self.drift is not None:
            self.drift.reset()

    @property
    def u_rest(self):
        """The input at rest before the first sample, as :meth:`reset` assumes it, in the
        plant's units: the operating point's, or the start inputs (an ODE's ``u0``)."""
        return self.state.u_start.copy() if self.vector else self._point.u

    def clip(self, u):
        """``u`` inside the input bounds (a number for one input, an array for several)."""
        if self.vector:
            return np.clip(np.asarray(u, dtype=float), self.u_min, self.u_max)
        return min(max(float(u), self.u_min), self.u_max)

    def _clip_deviation(self, u):
        low, high = self._deviation_bounds
        if self.vector:
            return np.clip(np.asarray(u, dtype=float), low, high)
        return min(max(float(u), low), high)

    def resume(self, *, y, setpoint, u, keep_model: bool = False, y_aux=None) -> None:
        """Take over a loop that holds ``y`` at input ``u`` (after a fault, a fallback or
        manual mode): the window as if this sample had held for all of it, the past
        inputs all ``u``. The next :meth:`step` (with this sample) then moves from ``u``
        with no jump from stale history: the velocity actor's increment is ``k_i e``
        alone, as a PI's would be.

        With the internal model, the model is set to its rest state at ``u`` (unless
        ``keep_model``: it followed every input the plant got, through :meth:`hold`)
        and the trim is kept, so the window holds ``(ŷ, sp - y + z)``.

        An absolute actor (:attr:`tracks`) is tracked: the next :meth:`step` returns
        ``u`` itself, and later ones the actor's output plus the difference of that first
        sample, decaying over :data:`TRACKING_SAMPLES` samples."""
        if self.vector:
            y, setpoint, y_aux = checked_sample(
                "OnnxController.resume", self.n_features, y, setpoint, y_aux
            )
            if not np.all(np.isfinite(u)) or np.size(u) != self.n_u:
                raise ValueError(f"OnnxController.resume needs {self.n_u} finite inputs, got u={u}")
        else:
            self._check_finite("resume", y, setpoint)
            if not math.isfinite(u):
                raise ValueError(f"OnnxController.resume needs a finite u, got u={u}")
            y, setpoint = self._point.deviation(y=y, setpoint=setpoint)
            u = u - self._point.u
        u = self._clip_deviation(u)
        if self.drift is not None and not keep_model:  # the model restarts: a gap
            self.drift.gap()
        self._held, self._bump = (u if self.tracks else None), None
        if self.model is not None and not keep_model:
            self.model.rest(u, y)
        self.state.resume(y=y, setpoint=setpoint, u=u, model=self.model, y_aux=y_aux)

    def hold(self, u) -> None:
        """A sample the controller did not choose, with ``u`` applied (a sensor fault
        held it): the internal model moves on ``u``, the trim and the window stay."""
        if not np.all(np.isfinite(u)):
            return
        held = self._clip_deviation(u - self._point.u)
        if self._held is not None:  # resumed, not yet stepped: the next write is this one
            self._held = held
        if self.model is not None:
            self.model.hold(held)

    def step(self, *, y, setpoint, y_aux=None):
        """The input ``u_t`` for the measured output ``y_t`` and set-point ``sp_t``: numbers
        for one loop; arrays for several (``y_aux``: the measured outputs without a
        set-point, an ODE plant's ``measured`` beyond ``tracked``)."""
        if self.vector:
            y, setpoint, y_aux = checked_sample(
                "OnnxController.step", self.n_features, y, setpoint, y_aux
            )
        else:
            self._check_finite("step", y, setpoint)
            y, setpoint = self._point.deviation(y=y, setpoint=setpoint)
        self.state.push(y=y, setpoint=setpoint, model=self.model, y_aux=y_aux)
        if self.drift is not None:
            self.drift.update(y=y, y_model=self.model.y_model, setpoint=setpoint)
        self.session.run_with_iobinding(self._binding)
        clipped = np.clip(self._u_array[0], *self._bounds)
        u_value = clipped.astype(np.float64) if self.vector else float(clipped[0])
        if self._held is not None or self._bump is not None:  # after a resume only
            u_value = self._tracked(u_value)
        self.state.record(u_value)
        if self.model is not None:
            self.model.advance(y=y, setpoint=setpoint, u=u_value)
        return u_value if self.vector else self._point.plant_u(u_value)

    def _tracked(self, u):
        """The actor's ``u`` (deviations) after a resume: the held input at the first
        step, then ``u`` plus the first step's difference, decaying."""
        if self._held is not None:
            self._bump, self._held = self._held - u, None
        else:
            self._bump = self._bump * self._decay
        tracked = self._clip_deviation(u + self._bump)
        if np.all(np.abs(self._bump) < 1e-9 * (self._bounds[1] - self._bounds[0])):
            self._bump = None  # handed over
        return tracked

    @staticmethod
    def _check_finite(method: str, y: float, setpoint: float) -> None:
        if not (math.isfinite(y) and math.isfinite(setpoint)):
            raise ValueError(
                f"OnnxController.{method} needs finite numbers, got y={y}, setpoint={setpoint}"
            )

    @property
    def setpoint_range(self) -> tuple[float, float] | None:
        """The set-points ``(low, high)`` the controller was trained for, the same for
        every tracked output, in the plant's units (None if the file does not say:
        exported without the run's config)."""
        value = _json(self.metadata.get(META_SETPOINT_RANGE))
        return None if value is None else (float(value[0]), float(value[1]))

    @property
    def pi_gains(self) -> dict[str, Any] | tuple[float, float] | None:
        """``(kp, ki)`` of the PI tuned on the training plant at the end of training, or
        for several loops ``{"pairs", "kp", "ki"}`` (lists) of its decentralised PI
        (None if the run has no comparison)."""
        value = _json(self.metadata.get(META_PI))
        if value is None:
            return None
        if "pairs" in value:
            return value
        return float(value["kp"]), float(value["ki"])

    def tuned_pi(self) -> PIController | DecentralisedPI | None:
        """The PI that training tuned, with this controller's input bounds and units (or
        None)."""
        gains = self.pi_gains
        if gains is None:
            return None
        if isinstance(gains, dict):
            u_start = np.broadcast_to(np.asarray(self.dims.get("u_start", 0.0), float), (self.n_u,))
            return DecentralisedPI(
                gains["pairs"], gains["kp"], gains["ki"], self.u_min, self.u_max, u_start
            )
        return PIController(*gains, self.u_min, self.u_max, u_start=self._point.u)

    @classmethod
    def load(cls, path: str | Path, *, threads: int = 1) -> OnnxController:
        """Load ``controller.onnx`` from a run directory, or an exported file itself.

        ``threads``: onnxruntime's intra-op threads; one is fastest for a graph this
        small (a step is a few small matrix products), and leaves the other cores alone.
        """
        path = Path(path)
        if path.is_dir():
            path = path / ONNX_FILE
        if not path.is_file():
            raise FileNotFoundError(
                f"no exported controller at {path}: export the run first "
                f"(python -m procrl.export run=<run dir>, which writes <run dir>/{ONNX_FILE}) "
                "or give the path of a .onnx file it wrote"
            )
        try:
            import onnxruntime
        except ImportError:
            raise ImportError(f"OnnxController needs onnxruntime: {INSTALL_HINT}") from None
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.execution_mode = onnxruntime.ExecutionMode.ORT_SEQUENTIAL
        options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.log_severity_level = 3  # errors only
        try:
            session = onnxruntime.InferenceSession(
                str(path), sess_options=options, providers=["CPUExecutionProvider"]
            )
        except Exception as error:
            first = str(error).splitlines()[0] if str(error) else ""
            raise ValueError(
                f"{path} is not a readable ONNX model (truncated or foreign?): "
                f"{type(error).__name__}: {first}"
            ) from None
        metadata = dict(session.get_modelmeta().custom_metadata_map)
        dims, padding = _check(path, metadata, session)
        structure = _json(metadata.get(META_STRUCTURE))
        try:
            model = None if structure is None else model_from_dict(structure)
            point = OperatingPoint.from_dict(_json(metadata.get(META_OPERATING_POINT)))
            return cls(session, dims, padding, metadata, model, point)
        except (TypeError, ValueError, KeyError) as error:
            raise ValueError(
                f"{path} has a broken {META_STRUCTURE} or {META_OPERATING_POINT} entry "
                f"({error}): export the run again"
            ) from None


def _json(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _bind(session: Any, window: np.ndarray, history: np.ndarray, u: np.ndarray) -> Any:
    """An I/O binding of the graph's inputs and output to these arrays' memory."""
    from onnxruntime import OrtValue

    binding = session.io_binding()
    binding.bind_ortvalue_input(INPUT_WINDOW, OrtValue.ortvalue_from_numpy(window))
    if history.size:
        binding.bind_ortvalue_input(INPUT_HISTORY, OrtValue.ortvalue_from_numpy(history))
    binding.bind_ortvalue_output(OUTPUT, OrtValue.ortvalue_from_numpy(u))
    return binding


def _check(path: Path, metadata: dict[str, str], session: Any) -> tuple[dict[str, Any], str]:
    """The dims and padding the file's metadata gives, checked against its graph."""
    if metadata.get(META_FORMAT) != FORMAT:
        raise ValueError(
            f"{path} is an ONNX model but not a procrl controller (no '{META_FORMAT}: "
            f"{FORMAT}' metadata): export a run with python -m procrl.export run=<run dir>"
        )
    if metadata.get(META_VERSION) not in READS:
        raise ValueError(
            f"{path} has procrl ONNX format version {metadata.get(META_VERSION)}; this "
            f"procrl reads versions {', '.join(READS)}: export the run again with this procrl"
        )
    try:
        dims = json.loads(metadata[META_DIMS])
        padding = metadata[META_PADDING]
        window, d_a = int(dims["window"]), int(dims["d_a"])
        n_features, n_u = int(dims.get("n_features", 2)), int(dims.get("n_u", 1))
        u_min = np.broadcast_to(np.asarray(dims["u_min"], dtype=float), (n_u,))
        u_max = np.broadcast_to(np.asarray(dims["u_max"], dtype=float), (n_u,))
        signals = _json(metadata.get(META_SIGNALS))
        channels = model_features(_json(metadata.get(META_STRUCTURE)))
        if signals is not None:
            n_y, n_aux = len(signals["y"]), len(signals["y_aux"])
            names_fit = len(signals["u"]) == n_u and 2 * n_y + n_aux == n_features
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(
            f"{path} has broken procrl metadata ({type(error).__name__}: {error}): "
            "export the run again"
        ) from None
    if padding not in PADDINGS:
        raise ValueError(
            f"{path} has {META_PADDING}={padding!r}; this procrl knows {', '.join(PADDINGS)}"
        )
    vector = n_u > 1 or n_features - channels > 2
    if window < 1 or d_a < 0 or n_u < 1 or n_features < 2 or (vector and signals is None):
        raise ValueError(
            f"{path} holds no controller this procrl steps (dims {dims}"
            + (", no procrl.signals" if vector and signals is None else "")
            + "): export the run again"
        )
    if signals is not None and not names_fit:
        raise ValueError(
            f"{path}: its {META_SIGNALS} {signals} do not fit its dims ({n_features} "
            f"features a sample, {n_u} inputs): export the run again"
        )
    if not np.all(u_min < u_max):
        raise ValueError(
            f"{path} has input bounds u_min={u_min.tolist()} not below u_max={u_max.tolist()}"
        )
    expected = {INPUT_WINDOW: [1, window, n_features]}
    if d_a:
        expected[INPUT_HISTORY] = [1, d_a, n_u]
    graph = {i.name: list(i.shape) for i in session.get_inputs()}
    outputs = {o.name: list(o.shape) for o in session.get_outputs()}
    if graph != expected or outputs != {OUTPUT: [1, n_u]}:
        raise ValueError(
            f"{path}: the graph's inputs {graph} and outputs {outputs} are not what its "
            f"metadata says ({expected} → {{'{OUTPUT}': [1, {n_u}]}}): export the run again"
        )
    return dims, padding


def _check_gain(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"PI gain {name} must be a finite number, got {value!r}")
    return float(value)


class PIController:
    """Discrete PI in velocity form, saturated without windup.

    ``u_t = clip(u_{t-1} + kp (e_t - e_{t-1}) + ki e_t, u_min, u_max)``, ``e = sp - y``,
    from ``u_{-1} = u_start`` and ``e_{-1} = 0`` (so ``u_0 = u_start + (kp + ki) e_0``:
    the proportional kick on the first error, as a positional PI ``kp e_t + ki Σ e``
    would give). The integrator is the clipped ``u_{t-1}`` itself, hence no windup.

    Parameters
    ----------
    kp : float
        Proportional gain [u unit / y unit]; negative for a reverse-acting process (a
        negative gain), with ``ki`` of the same sign.
    ki : float
        Integral gain per sample [u unit / (y unit · sample)].
    u_min, u_max : float, u_min < u_max
        Actuator limits [u unit].
    u_start : float
        The input at rest before the first sample [u unit]: 0 in deviations, the
        operating point's input in the plant's units.
    """

    def __init__(
        self, kp: float, ki: float, u_min: float, u_max: float, *, u_start: float = 0.0
    ) -> None:
        self.kp, self.ki = _check_gain("kp", kp), _check_gain("ki", ki)
        if self.kp * self.ki < 0:
            raise ValueError(
                f"PI gains kp = {kp} and ki = {ki} have opposite signs: both follow the "
                "sign of the process gain"
            )
        if not u_min < u_max:
            raise ValueError(f"PI u_min = {u_min} must be below u_max = {u_max}")
        self.u_min, self.u_max = float(u_min), float(u_max)
        self.u_start = float(u_start)
        self.reset()

    def __repr__(self) -> str:
        return f"PIController(kp={self.kp:.4g}, ki={self.ki:.4g})"

    def reset(self) -> None:
        """Plant at rest: ``u_{-1} = u_start``, ``e_{-1} = 0``."""
        self._u_last, self._error_last = self.u_start, 0.0

    def track(self, *, y: float, setpoint: float, u: float) -> None:
        """Record a sample where another law applied ``u``: the next :meth:`step`
        continues from that input and error, so taking over is bumpless."""
        self._u_last = min(max(float(u), self.u_min), self.u_max)
        self._error_last = float(setpoint) - float(y)

    def step(self, *, y: float, setpoint: float) -> float:
        """The input ``u_t`` [u unit] for the measured ``y_t`` and set-point ``sp_t``."""
        error = float(setpoint) - float(y)
        u = self._u_last + self.kp * (error - self._error_last) + self.ki * error
        self._u_last = min(max(u, self.u_min), self.u_max)
        self._error_last = error
        return self._u_last


class DecentralisedPI:
    """One velocity-form PI per pair ``(output i, input j)``:
    ``u_j,t = clip(u_j,t-1 + kp (e_i,t - e_i,t-1) + ki e_i,t, u_min_j, u_max_j)``, from
    the start input ``u0`` and ``e_{-1} = 0`` (as :class:`procrl.runtime.PIController`).
    An input without a pair holds ``u0``.

    Parameters
    ----------
    pairs : list of (int, int)
        ``(output, input)`` of each loop.
    kp, ki : list of float
        Gains per loop, signed like the paired channel's static gain [u unit / y unit].
    u_min, u_max, u0 : list of float
        Actuator limits and start input per input.
    """

    def __init__(
        self,
        pairs: Sequence[tuple[int, int]],
        kp: Sequence[float],
        ki: Sequence[float],
        u_min: Sequence[float],
        u_max: Sequence[float],
        u0: Sequence[float],
    ) -> None:
        self.pairs = [(int(i), int(j)) for i, j in pairs]
        self.kp, self.ki = np.asarray(kp, dtype=float), np.asarray(ki, dtype=float)
        self.u_min, self.u_max = np.asarray(u_min, float), np.asarray(u_max, float)
        self.u0 = np.asarray(u0, dtype=float)
        self.reset()

    def __repr__(self) -> str:
        loops = ", ".join(
            f"y{i + 1}-u{j + 1}: kp={kp:.4g} ki={ki:.4g}"
            for (i, j), kp, ki in zip(self.pairs, self.kp, self.ki, strict=True)
        )
        return f"DecentralisedPI({loops})"

    def as_dict(self) -> dict[str, list]:
        return {
            "pairs": [list(p) for p in self.pairs],
            "kp": self.kp.tolist(),
            "ki": self.ki.tolist(),
        }

    def reset(self) -> None:
        """Plant at rest: ``u_{-1} = u0``, ``e_{-1} = 0``."""
        self._u_last = self.u0.copy()
        self._error_last = np.zeros(len(self.pairs))

    def track(self, *, y, setpoint, u) -> None:
        """Record a sample where another law applied ``u``: the next :meth:`step`
        continues from those inputs and errors, so taking over is bumpless."""
        y_arr = np.atleast_1d(np.asarray(y, dtype=float))
        sp_arr = np.atleast_1d(np.asarray(setpoint, dtype=float))
        u_arr = np.broadcast_to(np.asarray(u, dtype=float), self.u0.shape)
        self._u_last = np.clip(u_arr, self.u_min, self.u_max)
        outputs = [i for i, _ in self.pairs]
        self._error_last = sp_arr[outputs] - y_arr[outputs]

    def step(self, *, y, setpoint):
        """The inputs ``u_t`` for the measured outputs ``y_t`` and set-points ``sp_t``
        (numbers for one output and input, arrays otherwise)."""
        y_arr = np.atleast_1d(np.asarray(y, dtype=float))
        sp_arr = np.atleast_1d(np.asarray(setpoint, dtype=float))
        outputs = [i for i, _ in self.pairs]
        inputs = [j for _, j in self.pairs]
        error = sp_arr[outputs] - y_arr[outputs]
        u = self._u_last.copy()
        u[inputs] = self._u_last[inputs] + self.kp * (error - self._error_last) + self.ki * error
        self._u_last = np.clip(u, self.u_min, self.u_max)
        self._error_last = error
        if self._u_last.size == 1 and np.ndim(y) == 0:
            return float(self._u_last[0])
        return self._u_last.copy()
