"""The plant a controller was trained on, simulated from the model its ONNX file
records (numpy, no torch): what ``procrl-plant-server model=<run dir or controller.onnx>``
serves, so that a loop is tried on a bench where only this runtime is installed.

``procrl.export`` writes the nominal plant into the file (``procrl.plant_model``): a
linear plant of one loop as an :class:`~procrl_runtime.linear_model.InternalModel`
(its state space, dead time included), a transfer-function matrix as a
:class:`~procrl_runtime.multi_loop.MultiLoopModel`, an ODE plant as an
:class:`~procrl_runtime.ode_model.ODEModel` (its own right-hand side). Stepped as a
plant, only their dynamics count: the trims and the mismatch filters of the internal
model are never run. The disturbances act as in procrl's process env: a step on the
outputs and on the applied inputs from a sample on, Gaussian noise on every measured
output.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from procrl_runtime.metadata import (
    INSTALL_HINT,
    META_OPERATING_POINT,
    META_PLANT_MODEL,
    META_SIGNALS,
    ONNX_FILE,
)
from procrl_runtime.models import model_from_dict
from procrl_runtime.ode_model import ODEModel
from procrl_runtime.operating_point import OperatingPoint
from procrl_runtime.plant_settings import disturbances


class ModelPlantError(ValueError):
    """A model plant that cannot be built from what it was given."""


class ModelPlant:
    """A recorded plant model stepped one sample per call, in the plant's units.

    Parameters
    ----------
    model : dict
        The model's recorded fields (``procrl.plant_model``; :func:`model_from_dict`).
    operating_point : dict or None
        The plant's units (an identified plant): ``y`` and ``u`` are PV and OP, the
        model steps their deviations.
    signals : dict or None
        ``{"y", "y_aux", "u"}``: the names of a plant of several outputs or inputs.
    noise_std : float
        Std of Gaussian noise on every measured output [its unit].
    output_step, output_step_time, input_step, input_step_time
        A step added to every output (and to every applied input) from that sample on.
    seed : int
        Of the noise.
    source : str
        Where the model came from, for :attr:`description`.
    """

    def __init__(
        self,
        model: Mapping[str, Any],
        *,
        operating_point: Mapping[str, Any] | None = None,
        signals: Mapping[str, Sequence[str]] | None = None,
        noise_std: float = 0.0,
        output_step: float = 0.0,
        output_step_time: int = 0,
        input_step: float = 0.0,
        input_step_time: int = 0,
        seed: int = 0,
        source: str = "a recorded model",
    ) -> None:
        self.model = model_from_dict(model)
        point = OperatingPoint.from_dict(operating_point)
        self._y0, self._u0 = (point.y, point.u) if point is not None else (0.0, 0.0)
        self.vector = signals is not None
        if self.vector:
            self._names = {key: [str(n) for n in signals[key]] for key in ("y", "y_aux", "u")}
        else:
            self._names = {"y": ["y"], "y_aux": [], "u": ["u"]}
        self.noise_std, self.seed, self.source = float(noise_std), int(seed), str(source)
        self.output_step, self.output_step_time = float(output_step), int(output_step_time)
        self.input_step, self.input_step_time = float(input_step), int(input_step_time)
        n_u = len(self._names["u"])
        bounds = (
            np.broadcast_to(np.asarray(b, float), (n_u,))
            for b in (self.model.u_min, self.model.u_max)
        )
        self.u_min, self.u_max = ([float(v) + self._u0 for v in b] for b in bounds)
        self.reset()

    @classmethod
    def from_file(cls, path: str | Path, **disturbances: Any) -> ModelPlant:
        """The plant recorded in an exported controller (a run directory holding
        ``controller.onnx``, or the file)."""
        path = Path(path)
        file = path / ONNX_FILE if path.is_dir() else path
        if not file.is_file():
            raise ModelPlantError(
                f"model={str(path)!r}: no such file (give a run directory holding "
                f"{ONNX_FILE}, or an exported .onnx file)"
            )
        try:
            import onnxruntime
        except ImportError:
            raise ModelPlantError(f"reading {file} needs onnxruntime: {INSTALL_HINT}") from None
        try:
            session = onnxruntime.InferenceSession(str(file), providers=["CPUExecutionProvider"])
        except Exception as error:  # onnxruntime's own errors have no common base class
            raise ModelPlantError(f"{file} is not a readable ONNX file ({error})") from None
        metadata = session.get_modelmeta().custom_metadata_map
        if META_PLANT_MODEL not in metadata:
            raise ModelPlantError(
                f"{file} records no plant model ({META_PLANT_MODEL}): export its run again "
                "with python -m procrl.export (a plant of unstable poles is not recorded)"
            )
        try:
            fields = {
                key: json.loads(metadata[meta]) if meta in metadata else None
                for key, meta in (
                    ("model", META_PLANT_MODEL),
                    ("operating_point", META_OPERATING_POINT),
                    ("signals", META_SIGNALS),
                )
            }
            return cls(**fields, **disturbances, source=str(file))
        except (KeyError, TypeError, ValueError) as error:
            raise ModelPlantError(f"{file}: its plant model cannot be built ({error})") from None

    @classmethod
    def from_config(cls, cfg: Any) -> ModelPlant:
        """The plant server's ``model=`` with its noise and disturbances."""
        if cfg.model is None:
            raise ModelPlantError(
                "model=<run dir or controller.onnx> is required: the plant that controller "
                "was trained on is served (procrl's plant configs: python -m "
                "procrl.plant_server plant=<name>, with procrl installed)"
            )
        return cls.from_file(str(cfg.model), **disturbances(cfg), seed=int(cfg.seed))

    def reset(self) -> None:
        """The plant at its start: at rest at the operating point (an ODE plant at the
        steady state of its start input)."""
        self.model.reset()
        self.rng = np.random.default_rng(self.seed)
        self._t = 0
        start = np.atleast_1d(np.asarray(self.model.u_last, float))
        self.u = [float(v) + self._u0 for v in start]
        self._measured = self._measure()

    @property
    def names(self) -> dict[str, list[str]]:
        return {key: list(value) for key, value in self._names.items()}

    @property
    def sample(self) -> int:
        return self._t

    @property
    def measured(self) -> list[float]:
        return list(self._measured)

    @property
    def y_start(self) -> list[float]:
        return self._measured[: len(self._names["y"])]

    @property
    def tracked_true(self) -> np.ndarray:
        """The tracked outputs now without the measurement noise (what a reward scores)."""
        return self.y_true.copy()

    @property
    def description(self) -> str:
        kind = type(self.model).__name__
        inputs = ", ".join(
            f"{n} in [{low:g}, {high:g}]"
            for n, low, high in zip(self._names["u"], self.u_min, self.u_max, strict=True)
        )
        return f"the plant model ({kind}) of {self.source} ({inputs})"

    def _measure(self) -> list[float]:
        """The measured outputs now: the tracked ones, then those without a set-point."""
        y = np.atleast_1d(np.asarray(self.model.y_model, float)) + self._y0
        if self.output_step and self._t >= self.output_step_time:
            y = y + self.output_step  # on the tracked outputs, as the process env adds it
        self.y_true = y.copy()  # the tracked outputs without the noise
        if isinstance(self.model, ODEModel) and self.model.aux.size:
            y = np.concatenate([y, self.model.aux_model])
        if self.noise_std:
            y = y + self.noise_std * self.rng.standard_normal(y.shape)
        return [float(v) for v in y]

    def step(self, u: Sequence[float]) -> list[float]:
        """One sample with the inputs ``u`` (clipped to the bounds); the measured outputs."""
        self.u = [
            min(max(float(v), low), high)
            for v, low, high in zip(u, self.u_min, self.u_max, strict=True)
        ]
        applied = np.asarray(self.u) - self._u0
        if self.input_step and self._t >= self.input_step_time:
            applied = applied + self.input_step
        self.model.hold(applied if self.vector else float(applied[0]))
        self._t += 1
        self._measured = self._measure()
        return self.measured
