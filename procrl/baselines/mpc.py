"""The model-based optimum of a plant with several loops or a nonlinear one:
receding-horizon control with the exact model and the exact cost of the reward.

At each step :class:`RecedingHorizon` solves

``min Σ_{k=0}^{H-1} Σ_i |sp_i - y_i,t+k+1| / s_y,i + sqrt(Σ_l α_l Σ_j (Δu_j,t+k-l+1 / s_u,j)²)``

over the inputs ``u_t … u_{t+H-1}`` within their bounds, the past inputs known, the
set-point held over the horizon (no preview), and applies ``u_t``. The model runs
beside the plant on the applied inputs from the start; the measured output's
difference to the model's, ``d = y_t - ŷ_t``, is added to every prediction, so a step
disturbance or a model error leaves no offset.

- A linear plant (a transfer-function matrix): the state-space model is exact, so one
  second-order-cone program a step (cvxpy, Clarabel) is the optimum.
- An ODE plant: the sampled nonlinear model (the same RK4 as the env) is linearised
  along the current plan, the cone program solved for the new plan, and again until the
  plan moves less than ``1e-4`` of the input range (sequential convex programming): at
  convergence the plan meets the optimality conditions of the nonlinear problem, with
  no smoothing of the absolute values or of the norm. This needs only the plant's torch
  right-hand side, so any ODE procrl simulates has its optimum.

The problem is built once (DPP): the model matrices along the plan, the state, the
set-point, the offset and the past inputs are parameters.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from procrl.plant.ode import ODESpec, rk4
from procrl.plant.protocol import EVAL_ALPHA
from procrl.plant.transforms import check_alpha

if TYPE_CHECKING:
    pass

_CLARABEL_SETTINGS = {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7}
_SCP_ITERATIONS = 8  # linearise-and-solve rounds per step at most (ODE plants)
_SCP_TOLERANCE = 1e-4  # ... until the plan moves less than this fraction of the input range


class _SampledODE:
    """The ODE plant's sample map ``x_{t+1} = F(x_t, u_t)`` (float64) and its Jacobians."""

    def __init__(self, plant: ODESpec) -> None:
        self.plant = plant
        self.c = np.zeros((plant.n_y, plant.n_x))
        for row, name in enumerate(plant.tracked):
            self.c[row, plant.states.index(name)] = 1.0
        self.d = np.zeros((plant.n_y, plant.n_u))

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``F`` over rows: ``x`` ``[N, n_x]``, ``u`` ``[N, n_u]``."""
        with torch.no_grad():
            out = rk4(
                self.plant.rhs,
                torch.as_tensor(x, dtype=torch.float64),
                torch.as_tensor(u, dtype=torch.float64),
                self.plant.sample_time,
                self.plant.substeps,
            )
        return out.numpy()

    def linearise(self, x: np.ndarray, u: np.ndarray):
        """``(A_k, B_k, c_k)`` with ``F(x, u) ≈ A_k x + B_k u + c_k`` around each row
        ``(x_k, u_k)``, by central differences in one batch."""
        h, n_x, n_u = x.shape[0], x.shape[1], u.shape[1]
        steps_x = 1e-6 * np.maximum(1.0, np.abs(x))
        steps_u = 1e-6 * np.maximum(1.0, np.abs(u))
        rows_x, rows_u = [x], [u]
        for k in range(n_x):
            for sign in (1.0, -1.0):
                shifted = x.copy()
                shifted[:, k] += sign * steps_x[:, k]
                rows_x.append(shifted)
                rows_u.append(u)
        for k in range(n_u):
            for sign in (1.0, -1.0):
                shifted = u.copy()
                shifted[:, k] += sign * steps_u[:, k]
                rows_x.append(x)
                rows_u.append(shifted)
        out = self.step(np.concatenate(rows_x), np.concatenate(rows_u)).reshape(-1, h, n_x)
        nominal = out[0]
        a = np.stack(
            [(out[1 + 2 * k] - out[2 + 2 * k]) / (2 * steps_x[:, k : k + 1]) for k in range(n_x)],
            axis=-1,
        )
        base = 1 + 2 * n_x
        b = np.stack(
            [
                (out[base + 2 * k] - out[base + 1 + 2 * k]) / (2 * steps_u[:, k : k + 1])
                for k in range(n_u)
            ],
            axis=-1,
        )
        c = nominal - np.einsum("hij,hj->hi", a, x) - np.einsum("hij,hj->hi", b, u)
        return a, b, c


class RecedingHorizon:
    """The optimum of :mod:`procrl.baselines.mpc` for one plant copy.

    Parameters
    ----------
    plant : TransferMatrix or ODESpec
        The exact process, its bounds and its reward scales.
    alpha : list of float
        Diagonal of ``Q`` of the input-increment penalty.
    horizon : int >= 1
        Prediction and control horizon ``H`` [samples].
    """

    def __init__(
        self, plant: object, alpha: Sequence[float] = EVAL_ALPHA, horizon: int = 30
    ) -> None:
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"optimum horizon must be an integer >= 1 [samples], got {horizon!r}")
        self.plant, self.horizon = plant, horizon
        self.weights = np.asarray(check_alpha(alpha))
        self.n_y, self.n_u = plant.n_y, plant.n_u
        self.y_scale = np.asarray(getattr(plant, "y_scale", None) or [1.0] * self.n_y, float)
        self.u_scale = np.asarray(getattr(plant, "u_scale", None) or [1.0] * self.n_u, float)
        self.u_min, self.u_max = np.asarray(plant.u_min, float), np.asarray(plant.u_max, float)
        if isinstance(plant, ODESpec):
            self.model = _SampledODE(plant)
            self.n_x = plant.n_x
            self._x_start = np.asarray(plant.x_start, dtype=float)
            self._u_start = np.asarray(plant.u0, dtype=float)
            self._c, self._d = self.model.c, self.model.d
        else:
            self.model = None
            a, b, c, d = plant.state_space()
            self._a, self._b, self._c, self._d = a, b, c, d
            self.n_x = a.shape[0]
            self._x_start, self._u_start = np.zeros(self.n_x), np.zeros(self.n_u)
        self._build()
        self.reset()

    def _build(self) -> None:
        # imported here: cvxpy takes over a second to import; only the references need it
        import cvxpy as cp

        h, n_x, n_u, lags = self.horizon, self.n_x, self.n_u, self.weights.size
        self._x0 = cp.Parameter(n_x, name="x0")
        self._setpoint = cp.Parameter(self.n_y, name="setpoint")
        self._offset = cp.Parameter(self.n_y, name="offset")
        self._past = cp.Parameter((lags, n_u), name="u_past") if lags else None
        u = cp.Variable((h, n_u), name="u")
        x = cp.Variable((h + 1, n_x), name="x")
        constraints = [x[0] == self._x0, u >= self.u_min[None, :], u <= self.u_max[None, :]]
        if self.model is None:
            constraints.append(x[1:] == x[:-1] @ self._a.T + u @ self._b.T)
            self._a_k = self._b_k = self._c_k = None
            self._centre = None
        else:
            self._a_k = [cp.Parameter((n_x, n_x), name=f"A{k}") for k in range(h)]
            self._b_k = [cp.Parameter((n_x, n_u), name=f"B{k}") for k in range(h)]
            self._c_k = cp.Parameter((h, n_x), name="c")
            self._centre = cp.Parameter((h, n_u), name="u_plan")
            constraints += [
                x[k + 1] == self._a_k[k] @ x[k] + self._b_k[k] @ u[k] + self._c_k[k]
                for k in range(h)
            ]
            # a trust region around the plan the model was linearised along
            span = self.u_max - self.u_min
            constraints += [cp.abs(u - self._centre) <= 0.25 * span[None, :]]
        y = x[1:] @ self._c.T + u @ self._d.T + cp.reshape(self._offset, (1, self.n_y), order="C")
        tracking = cp.abs(cp.reshape(self._setpoint, (1, self.n_y), order="C") - y)
        cost = cp.sum(tracking @ (1.0 / self.y_scale))
        if np.any(self.weights > 0):
            inputs = cp.vstack([self._past, u]) if lags else u
            moves = (inputs[1:] - inputs[:-1]) @ np.diag(1.0 / self.u_scale)  # [lags-1+h, n_u]
            # row k of lag j: the move u_{t+k-j} - u_{t+k-j-1}, weighted by alpha_{j+1}
            terms = [
                math.sqrt(w) * moves[lags - 1 - j : lags - 1 - j + h]
                for j, w in enumerate(self.weights)
            ]
            cost += cp.sum(cp.norm(cp.hstack(terms), 2, axis=1))
        self._problem = cp.Problem(cp.Minimize(cost), constraints)
        if not self._problem.is_dpp():
            raise RuntimeError("the optimum's cone program is not DPP: it would be rebuilt")
        self._u, self._x = u, x

    def reset(self) -> None:
        """The plant at its start: the model at the start state, the past inputs ``u0``."""
        self._x_hat = self._x_start.copy()
        self._u_last = self._u_start.copy()
        self._past_inputs = np.tile(self._u_start, (self.weights.size, 1))
        self._plan = np.tile(self._u_start, (self.horizon, 1))
        self._states = np.tile(self._x_start, (self.horizon + 1, 1))  # the plan's x_0 … x_H

    def _solve(self) -> np.ndarray:
        import cvxpy as cp  # loaded by _build already

        with warnings.catch_warnings():  # OPTIMAL_INACCURATE is accepted just below
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            self._problem.solve(solver=cp.CLARABEL, **_CLARABEL_SETTINGS)
        if self._problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            raise RuntimeError(f"optimum cone program: {self._problem.status}")
        return np.asarray(self._u.value)

    def _plan_nonlinear(self) -> np.ndarray:
        """Sequential convex programming from the last plan shifted: linearise the sample
        map at every ``(x_k, u_k)`` of the plan (one batched RK4 call), solve, and take
        the solution's inputs and states as the next plan, until neither moves. A fixed
        point satisfies ``x_{k+1} = F(x_k, u_k)`` exactly (a linearisation is exact at
        its point), so no sequential simulation of the plan is needed."""
        plan = np.vstack([self._plan[1:], self._plan[-1:]])
        states = np.vstack([self._x_hat[None], self._states[2:]])  # x_0 … x_{H-1}
        span = self.u_max - self.u_min
        for _ in range(_SCP_ITERATIONS):
            states[0] = self._x_hat
            a, b, c = self.model.linearise(states, plan)
            for k in range(self.horizon):
                self._a_k[k].value, self._b_k[k].value = a[k], b[k]
            self._c_k.value, self._centre.value = c, plan
            new = self._solve()
            new_states = np.asarray(self._x.value)
            moved_u = float(np.max(np.abs(new - plan) / span))
            moved_x = float(
                np.max(np.abs(new_states[:-1] - states) / np.maximum(1.0, np.abs(states)))
            )
            plan, states = new, new_states[:-1]
            if max(moved_u, moved_x) < _SCP_TOLERANCE:
                break
        self._states = np.asarray(self._x.value)
        return plan

    def step(self, *, y, setpoint):
        """The first move ``u_t`` of the optimal plan for ``y_t`` and ``sp_t`` (numbers
        for one output and input, arrays otherwise)."""
        y_arr = np.atleast_1d(np.asarray(y, dtype=float))
        sp_arr = np.atleast_1d(np.asarray(setpoint, dtype=float))
        predicted = self._c @ self._x_hat + self._d @ self._u_last
        self._x0.value = self._x_hat
        self._setpoint.value = sp_arr
        self._offset.value = y_arr - predicted
        if self._past is not None:
            self._past.value = self._past_inputs
        plan = self._solve() if self.model is None else self._plan_nonlinear()
        u = np.clip(plan[0], self.u_min, self.u_max)
        if self.model is None:
            self._x_hat = self._a @ self._x_hat + self._b @ u
        else:
            self._x_hat = self.model.step(self._x_hat[None], u[None])[0]
        self._plan = plan
        if self.weights.size:
            self._past_inputs = np.vstack([self._past_inputs[1:], u[None]])
        self._u_last = u
        return float(u[0]) if u.size == 1 and np.ndim(y) == 0 else u.copy()
