"""The nonlinear internal model (:class:`ODEModel`): an ODE plant's own right-hand
side, recorded by name and imported where the controller runs, integrated by the RK4
(:func:`rk4`) that procrl's env uses too.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Mapping
from typing import Any

import numpy as np

from procrl_runtime.multi_loop import MultiLoopModel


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


# right-hand sides recorded under a name procrl gives them too: where procrl is not
# installed, the runtime's own
RENAMED = {"procrl.plant.cstr:cstr": "procrl_runtime.cstr:cstr"}


def _importable(path: str) -> bool:
    try:
        return importlib.util.find_spec(path.partition(":")[0]) is not None
    except (ImportError, ValueError):
        return False


def import_function(path: str):
    """The function ``module:name`` names (the right-hand side of an :class:`ODEModel`);
    an error that says how to make it importable if it is not."""
    path = RENAMED.get(str(path), str(path)) if not _importable(str(path)) else str(path)
    module_name, _, name = path.partition(":")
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
    as torch tensors (``procrl_runtime.cstr`` shows how), and be importable where the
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
