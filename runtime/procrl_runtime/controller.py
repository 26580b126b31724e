"""The exported controller run with onnxruntime: :class:`OnnxController`.

It has the interface of procrl's torch ``Controller`` (``load``, ``reset``, ``step``)
and rebuilds the same window, input history and internal model from the ONNX file's
metadata (:mod:`procrl_runtime.metadata`), so it returns the same inputs (to float32
rounding) for the same measurements, in the plant's units where the file has them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from procrl_runtime.drift import monitor_for
from procrl_runtime.linear_model import InternalModel
from procrl_runtime.metadata import (
    INPUT_HISTORY,
    INPUT_WINDOW,
    INSTALL_HINT,
    META_NETWORK,
    META_OPERATING_POINT,
    META_PI,
    META_SETPOINT_RANGE,
    META_SIGNALS,
    META_STRUCTURE,
    META_TRAINING,
    ONNX_FILE,
    OUTPUT,
    _check,
    _json,
    model_features,
)
from procrl_runtime.models import model_from_dict
from procrl_runtime.multi_loop import MultiLoopModel
from procrl_runtime.operating_point import OperatingPoint
from procrl_runtime.pi import DecentralisedPI, PIController
from procrl_runtime.window import StateWindow, checked_sample

# An absolute actor taking over a loop (resume) writes first the input the plant holds,
# then hands over to its own output with the difference decaying over this many
# samples (e^{-k/T}): a DCS's output tracking on the switch to automatic.
TRACKING_SAMPLES = 10.0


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


def _bind(session: Any, window: np.ndarray, history: np.ndarray, u: np.ndarray) -> Any:
    """An I/O binding of the graph's inputs and output to these arrays' memory."""
    from onnxruntime import OrtValue

    binding = session.io_binding()
    binding.bind_ortvalue_input(INPUT_WINDOW, OrtValue.ortvalue_from_numpy(window))
    if history.size:
        binding.bind_ortvalue_input(INPUT_HISTORY, OrtValue.ortvalue_from_numpy(history))
    binding.bind_ortvalue_output(OUTPUT, OrtValue.ortvalue_from_numpy(u))
    return binding
