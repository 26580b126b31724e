"""The model-based optimum: receding-horizon control with the exact plant and cost."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from procrl.plant.protocol import EVAL_ALPHA
from procrl.plant.spec import PlantSpec
from procrl.plant.transforms import check_alpha

if TYPE_CHECKING:
    import cvxpy as cp

# Near steady state the optimal cost is ~0 and Clarabel's default 1e-8 duality-gap
# tolerances sit at the float32 noise of the measured y; 1e-7 [y unit] is still exact.
_CLARABEL_SETTINGS = {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7}


def _prediction_matrices(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, horizon: int
) -> tuple[np.ndarray, np.ndarray]:
    """``Φ``, ``Γ`` with ``[y_{t+1} … y_{t+H}] = Φ x_t + Γ [u_t … u_{t+H-1}]`` (no offset)."""
    powers = [np.eye(a.shape[0])]
    for _ in range(horizon):
        powers.append(a @ powers[-1])
    free = np.vstack([c @ powers[k + 1] for k in range(horizon)])
    forced = np.zeros((horizon, horizon))
    for k in range(horizon):
        for j in range(k + 1):
            forced[k, j] = (c @ powers[k - j] @ b)[0, 0]
        forced[k, k] += d[0, 0]
    return free, forced


class OptimalController:
    """The model-based optimum: the reference that knows the plant (not learnable from data).

    Receding-horizon control with the exact plant model and the exact cost of the
    reward. At each step it solves the second-order-cone program

    ``min Σ_{k=0}^{H-1} |sp_t - y_{t+k+1}| + ||Δu_{t+k}||_Q``, ``u_min <= u <= u_max``,

    with ``||Δu_{t+k}||_Q = sqrt(Σ_j alpha_j (u_{t+k-j+1} - u_{t+k-j})^2)``, the past
    inputs known, and applies only ``u_t``. No preview: the set-point is held at its
    current value over the horizon. Its state estimate is propagated with the exact model
    from the inputs it applied, from rest; an output offset ``d = y_t - C x_t - D u_{t-1}``
    is added to the predictions, so a step output disturbance leaves no offset. The
    problem is built once (DPP) and only its parameters change per step (Clarabel).

    Parameters
    ----------
    plant : PlantSpec
        The exact process and its actuator limits.
    alpha : list of float
        Diagonal of ``Q`` (``[]``: ``Q = 0``, a linear program).
    horizon : int >= 1
        Prediction and control horizon ``H`` [samples].
    """

    def __init__(
        self, plant: PlantSpec, alpha: Sequence[float] = EVAL_ALPHA, horizon: int = 30
    ) -> None:
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"optimum horizon must be an integer >= 1 [samples], got {horizon!r}")
        self.plant, self.horizon = plant, horizon
        self.weights = np.asarray(check_alpha(alpha))
        self._a, self._b, self._c, self._d = plant.state_space()
        free, forced = _prediction_matrices(self._a, self._b, self._c, self._d, horizon)
        self._problem, self._u = self._build(free, forced)
        self.reset()

    def _build(self, free: np.ndarray, forced: np.ndarray) -> tuple[cp.Problem, cp.Variable]:
        # imported here: cvxpy takes 1.2–1.6 s to import, a quarter of the start-up of
        # python -m procrl.train, and only the optimum (the final comparison) needs it
        import cvxpy as cp

        lags = self.weights.size
        self._state = cp.Parameter(free.shape[1], name="x")
        self._setpoint = cp.Parameter(name="setpoint")
        self._offset = cp.Parameter(name="offset")
        self._past = cp.Parameter(lags, name="u_past") if lags else None  # u_{t-L} … u_{t-1}
        u = cp.Variable(self.horizon, name="u")
        y = free @ self._state + forced @ u + self._offset
        cost = cp.sum(cp.abs(self._setpoint - y))
        if np.any(self.weights > 0):
            inputs = cp.hstack([self._past, u])
            increments = inputs[1:] - inputs[:-1]
            # Row j: increment u_{t+k-j} - u_{t+k-j-1} for k = 0 … H-1, weighted by alpha_{j+1}.
            rows = [
                math.sqrt(w) * increments[lags - 1 - j : lags - 1 - j + self.horizon]
                for j, w in enumerate(self.weights)
            ]
            cost += cp.sum(cp.norm(cp.vstack(rows), 2, axis=0))
        bounds = [u >= self.plant.u_min, u <= self.plant.u_max]
        problem = cp.Problem(cp.Minimize(cost), bounds)
        if not problem.is_dpp():
            raise RuntimeError("the optimum's SOCP is not DPP: it would be rebuilt every step")
        return problem, u

    def reset(self) -> None:
        """Plant at rest: state estimate zero, past inputs zero."""
        self._x_hat = np.zeros(self._a.shape[0])
        self._past_inputs = np.zeros(self.weights.size)
        self._u_last = 0.0

    def step(self, *, y: float, setpoint: float) -> float:
        """The first move ``u_t`` [u unit] of the optimal plan for ``y_t`` and ``sp_t``."""
        offset = float(y) - float(self._c[0] @ self._x_hat) - self._d[0, 0] * self._u_last
        self._state.value = self._x_hat
        self._setpoint.value = float(setpoint)
        self._offset.value = offset
        if self._past is not None:
            self._past.value = self._past_inputs
        import cvxpy as cp  # loaded by _build already

        with warnings.catch_warnings():  # OPTIMAL_INACCURATE is accepted just below
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            self._problem.solve(solver=cp.CLARABEL, **_CLARABEL_SETTINGS)
        if self._problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            raise RuntimeError(f"optimum SOCP at set-point {setpoint}: {self._problem.status}")
        u = float(np.clip(self._u.value[0], self.plant.u_min, self.plant.u_max))
        self._x_hat = self._a @ self._x_hat + self._b[:, 0] * u
        self._past_inputs = np.append(self._past_inputs[1:], u)
        self._u_last = u
        return u
