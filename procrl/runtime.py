"""Run an exported controller (``python -m procrl.export``) with onnxruntime, without torch.

:class:`OnnxController` has the interface of :class:`procrl.rl.controller.Controller`
(``load``, ``reset``, ``step``) and rebuilds the same window and input history from the
ONNX file's metadata, so it returns the same inputs (to float32 rounding) for the same
measurements.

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

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

# What procrl.export writes and this module reads (kept here: procrl.files imports torch).
ONNX_FILE = "controller.onnx"  # the exported controller in a run directory
FORMAT = "procrl.onnx_controller"
VERSION = 2  # 2 adds procrl.structure (the internal model); version 1 files have none
READS = ("1", "2")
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
META_STRUCTURE = "procrl.structure"  # JSON of InternalModel.as_dict(), absent: none
INSTALL_HINT = "pip install 'procrl[deploy]' (or: pip install numpy onnxruntime)"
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

    @property
    def y_model(self) -> float:
        """``ŷ_t``, the model's output for the inputs applied so far."""
        return float(self.c[0] @ self.x + self.d[0, 0] * self.u_last)

    def _mismatch(self, y: float) -> float:
        """``m_t``: the filtered mismatch with the measured ``y_t``."""
        return self.mismatch + self.smoothing * (float(y) - self.y_model - self.mismatch)

    def features(self, *, y: float, setpoint: float) -> tuple[float, float]:
        """``(ŷ_t, ê_t)``: what the actor's window holds for the measured ``y_t``."""
        y_model = self.y_model
        if not self.mismatch_filter:
            return y_model, float(setpoint) - float(y) + self.trim
        return y_model, float(setpoint) - y_model - self._mismatch(y) + self.trim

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
        self.hold(u)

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

    def features(self, *, y, setpoint) -> tuple[np.ndarray, np.ndarray]:
        """``(ŷ_t, ê_t)`` per output for the measured ``y_t``."""
        y, setpoint = np.asarray(y, float), np.asarray(setpoint, float)
        y_model = self.y_model
        if not self.mismatch_filter:
            return y_model, setpoint - y + self.trim
        mismatch = self.mismatch + self.smoothing * (y - y_model - self.mismatch)
        return y_model, setpoint - y_model - mismatch + self.trim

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
    network takes: ``window [1, d_y + 1, 2]``, the feature tuples ``(y, sp - y)`` (or the
    internal model's ``(ŷ, ê)``) oldest first, and ``u_history [1, d_a, 1]``,
    ``u_{t-d_a} … u_{t-1}``. Before the first sample the window holds ``(0, 0)``
    (``padding="rest"``) or that sample repeated (``"same"``), the past inputs the
    start's (zero, or an ODE plant's ``u0``). A plant with several outputs or inputs
    has ``n_features`` per sample and ``n_u`` per input (``push_vector``, ``record_vector``).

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
    def vector_features(y, setpoint, model, y_aux=None) -> np.ndarray:
        """One sample's features for several outputs: ``(y_1 … y_n, e_1 … e_n)`` (or the
        model's ``(ŷ, ê)``), then the measured outputs without a set-point."""
        y, setpoint = np.asarray(y, dtype=np.float64), np.asarray(setpoint, dtype=np.float64)
        first, second = (
            (y, setpoint - y) if model is None else model.features(y=y, setpoint=setpoint)
        )
        parts = [first, second] + (
            [np.asarray(y_aux, dtype=np.float64)] if y_aux is not None else []
        )
        return np.concatenate(parts)

    def push_vector(self, *, y, setpoint, model=None, y_aux=None) -> None:
        """:meth:`push` for several outputs (or an ODE plant's extra measurements)."""
        sample = self.vector_features(y, setpoint, model, y_aux)
        window = self.window[0]
        if not self._started:
            window[:] = 0.0 if self.padding == "rest" else sample
            self._started = True
        else:
            window[:-1] = window[1:]
        window[-1] = sample

    def record_vector(self, u) -> None:
        """:meth:`record` of the inputs ``u_t`` of several actuators."""
        history = self.u_history[0]
        if history.shape[0]:
            history[:-1] = history[1:]
            history[-1] = u

    @staticmethod
    def features(y: float, setpoint: float, model: InternalModel | None) -> tuple[float, float]:
        """One sample's tuple in float64 (rounded to float32 when stored, as torch.tensor)."""
        if model is None:
            return float(y), float(setpoint) - float(y)
        return model.features(y=y, setpoint=setpoint)

    def push(self, *, y: float, setpoint: float, model: InternalModel | None = None) -> None:
        """Add the sample of ``y_t`` and ``sp_t``, dropping the oldest."""
        sample = self.features(y, setpoint, model)
        window = self.window[0]
        if not self._started:
            window[:] = (0.0, 0.0) if self.padding == "rest" else sample
            self._started = True
        else:
            window[:-1] = window[1:]
        window[-1] = sample

    def record(self, u: float) -> None:
        """Add the input ``u_t`` applied (clipped) for the last pushed sample."""
        history = self.u_history[0, :, 0]
        if history.size:
            history[:-1] = history[1:]
            history[-1] = u

    def resume(
        self, *, y: float, setpoint: float, u: float, model: InternalModel | None = None
    ) -> None:
        """The loop held at ``y`` by ``u``: every sample in the window this one, every
        past input ``u``."""
        self.window[0][:] = self.features(y, setpoint, model)
        self._started = True
        self.u_history.fill(u)


class OnnxController:
    """An exported actor with the window and input history that training built for it.

    Use :meth:`load`; ``reset()`` before each episode, then one ``step`` per sample.

    Parameters
    ----------
    session : onnxruntime.InferenceSession
        The exported graph: ``window [1, d_y + 1, 2]`` (and ``u_history [1, d_a, 1]``
        when ``d_a > 0``) → ``u [1, 1]``, all float32.
    dims : mapping
        The fields of ``procrl.rl.networks.Dims`` (``window``, ``d_a``, ``u_min``, ``u_max``, …).
    window_padding : {"rest", "same"}
        What the window holds before the first sample: zeros, or that sample repeated.
    metadata : mapping, optional
        The file's metadata (every ``metadata_props`` entry), kept as :attr:`metadata`.
    model : InternalModel, optional
        The internal-model structure the controller was trained in (``procrl.plant.structure``
        in the metadata): the window then holds ``(ŷ, ê)`` instead of ``(y, sp - y)``.
    """

    def __init__(
        self,
        session: Any,
        dims: Mapping[str, Any],
        window_padding: str,
        metadata: Mapping[str, str] | None = None,
        model: InternalModel | None = None,
    ) -> None:
        self.state = StateWindow(int(dims["window"]), int(dims["d_a"]), window_padding)
        self.session = session
        self.dims = dict(dims)
        self.window_padding = window_padding
        self.metadata = dict(metadata or {})
        self.model = model
        self.u_min, self.u_max = float(dims["u_min"]), float(dims["u_max"])
        # the torch controller clamps its float32 output with bounds cast to float32
        self._bounds = np.float32(self.u_min), np.float32(self.u_max)
        # The graph reads the state's arrays and writes u in place (an I/O binding: no
        # copies, no feed dict per call).
        self._u_array = np.zeros((1, 1), dtype=np.float32)
        self._binding = _bind(session, self.state.window, self.state.u_history, self._u_array)
        self.reset()

    @property
    def d_y(self) -> int:
        return self.state.window.shape[1] - 1

    @property
    def d_a(self) -> int:
        return self.state.u_history.shape[1]

    def reset(self) -> None:
        """Plant at rest: history cleared, past inputs zero (the model at rest, no trim)."""
        self.state.reset()
        if self.model is not None:
            self.model.reset()

    def resume(self, *, y: float, setpoint: float, u: float, keep_model: bool = False) -> None:
        """Take over a loop that holds ``y`` at input ``u`` (after a fault, a fallback or
        manual mode): the window as if this sample had held for all of it, the past
        inputs all ``u``. The next :meth:`step` (with this sample) then moves from ``u``
        with no jump from stale history: the velocity actor's increment is ``k_i e``
        alone, as a PI's would be.

        With the internal model, the model is set to its rest state at ``u`` (unless
        ``keep_model``: it followed every input the plant got, through :meth:`hold`)
        and the trim is kept, so the window holds ``(ŷ, sp - y + z)``."""
        self._check_finite("resume", y, setpoint)
        if not math.isfinite(u):
            raise ValueError(f"OnnxController.resume needs a finite u, got u={u}")
        u = min(max(float(u), self.u_min), self.u_max)
        if self.model is not None and not keep_model:
            self.model.rest(u, y)
        self.state.resume(y=y, setpoint=setpoint, u=u, model=self.model)

    def hold(self, u: float) -> None:
        """A sample the controller did not choose, with ``u`` applied (a sensor fault
        held it): the internal model moves on ``u``, the trim and the window stay."""
        if self.model is not None and math.isfinite(u):
            self.model.hold(min(max(float(u), self.u_min), self.u_max))

    def step(self, *, y: float, setpoint: float) -> float:
        """The input ``u_t`` for the measured output ``y_t`` and set-point ``sp_t``."""
        self._check_finite("step", y, setpoint)
        self.state.push(y=y, setpoint=setpoint, model=self.model)
        self.session.run_with_iobinding(self._binding)
        u_value = float(np.clip(self._u_array[0, 0], *self._bounds))
        self.state.record(u_value)
        if self.model is not None:
            self.model.advance(y=y, setpoint=setpoint, u=u_value)
        return u_value

    @staticmethod
    def _check_finite(method: str, y: float, setpoint: float) -> None:
        if not (math.isfinite(y) and math.isfinite(setpoint)):
            raise ValueError(
                f"OnnxController.{method} needs finite numbers, got y={y}, setpoint={setpoint}"
            )

    @property
    def setpoint_range(self) -> tuple[float, float] | None:
        """The set-points ``(low, high)`` the controller was trained for (None if the
        file does not say: exported without the run's config)."""
        value = _json(self.metadata.get(META_SETPOINT_RANGE))
        return None if value is None else (float(value[0]), float(value[1]))

    @property
    def pi_gains(self) -> tuple[float, float] | None:
        """``(kp, ki)`` of the PI tuned on the training plant at the end of training
        (None if the run has no comparison)."""
        value = _json(self.metadata.get(META_PI))
        return None if value is None else (float(value["kp"]), float(value["ki"]))

    def tuned_pi(self) -> PIController | None:
        """The PI that training tuned, with this controller's input bounds (or None)."""
        gains = self.pi_gains
        return None if gains is None else PIController(*gains, self.u_min, self.u_max)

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
            model = None if structure is None else InternalModel.from_dict(structure)
        except (TypeError, ValueError) as error:
            raise ValueError(
                f"{path} has a broken {META_STRUCTURE} entry ({error}): export the run again"
            ) from None
        return cls(session, dims, padding, metadata, model)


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
        u_min, u_max = float(dims["u_min"]), float(dims["u_max"])
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(
            f"{path} has broken procrl metadata ({type(error).__name__}: {error}): "
            "export the run again"
        ) from None
    if padding not in PADDINGS:
        raise ValueError(
            f"{path} has {META_PADDING}={padding!r}; this procrl knows {', '.join(PADDINGS)}"
        )
    if dims.get("n_features", 2) != 2 or dims.get("n_u", 1) != 1 or window < 1 or d_a < 0:
        raise ValueError(
            f"{path} is not a single-input single-output controller with a window of at "
            f"least one sample (dims {dims}): the runtime steps SISO controllers only"
        )
    if not u_min < u_max:
        raise ValueError(f"{path} has input bounds u_min={u_min} >= u_max={u_max}")
    expected = {INPUT_WINDOW: [1, window, 2]}
    if d_a:
        expected[INPUT_HISTORY] = [1, d_a, 1]
    graph = {i.name: list(i.shape) for i in session.get_inputs()}
    outputs = {o.name: list(o.shape) for o in session.get_outputs()}
    if graph != expected or outputs != {OUTPUT: [1, 1]}:
        raise ValueError(
            f"{path}: the graph's inputs {graph} and outputs {outputs} are not what its "
            f"metadata says ({expected} → {{'{OUTPUT}': [1, 1]}}): export the run again"
        )
    return dims, padding


def _check_gain(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
        raise ValueError(f"PI gain {name} must be a number >= 0, got {value!r}")
    return float(value)


class PIController:
    """Discrete PI in velocity form, saturated without windup.

    ``u_t = clip(u_{t-1} + kp (e_t - e_{t-1}) + ki e_t, u_min, u_max)``, ``e = sp - y``,
    from ``u_{-1} = 0`` and ``e_{-1} = 0`` (so ``u_0 = (kp + ki) e_0``: the proportional
    kick on the first error, as a positional PI ``kp e_t + ki Σ e`` would give). The
    integrator is the clipped ``u_{t-1}`` itself, hence no windup.

    Parameters
    ----------
    kp : float >= 0
        Proportional gain [u unit / y unit].
    ki : float >= 0
        Integral gain per sample [u unit / (y unit · sample)].
    u_min, u_max : float, u_min < u_max
        Actuator limits [u unit].
    """

    def __init__(self, kp: float, ki: float, u_min: float, u_max: float) -> None:
        self.kp, self.ki = _check_gain("kp", kp), _check_gain("ki", ki)
        if not u_min < u_max:
            raise ValueError(f"PI u_min = {u_min} must be below u_max = {u_max}")
        self.u_min, self.u_max = float(u_min), float(u_max)
        self.reset()

    def __repr__(self) -> str:
        return f"PIController(kp={self.kp:.4g}, ki={self.ki:.4g})"

    def reset(self) -> None:
        """Plant at rest: ``u_{-1} = 0``, ``e_{-1} = 0``."""
        self._u_last, self._error_last = 0.0, 0.0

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
