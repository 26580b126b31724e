"""The tuned PI baseline: the velocity-form PI, tuned by simulation on the training
plant's cost (the SIMC rule on an FOPDT fit is :mod:`procrl.baselines.simc`)."""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from procrl.baselines.reference import rollout_controllers
from procrl.files import METRICS_FILE
from procrl.plant.env import make_eval_env
from procrl.plant.metrics import episode_metrics
from procrl.plant.protocol import EVAL_ALPHA, TUNING_SETPOINTS, tuning_setpoints
from procrl.plant.spec import PlantSpec
from procrl.plant.transforms import check_alpha
from procrl_runtime import PIController

_GRID_POINTS = 31  # per gain axis of the coarse tuning grid


def simulate_pi_returns(
    plant: PlantSpec,
    kp: np.ndarray,
    ki: np.ndarray,
    setpoints: Sequence[float],
    *,
    alpha: Sequence[float] = EVAL_ALPHA,
    steps: int = 200,
) -> np.ndarray:
    """Episode returns of PIs on the state-space plant, vectorised over gains and set-points.

    The same plant, time convention and reward as ``make_eval_env`` (in float64).

    Parameters
    ----------
    kp, ki : array of shape ``[G]``
        Gain pairs to simulate (see :class:`PIController`).
    setpoints : sequence of float, length ``S``
        One episode from rest per set-point [y unit].

    Returns
    -------
    ndarray of shape ``[G, S]``
        ``Σ_t r_t`` per gain pair and set-point.
    """
    a, b, c, d = plant.state_space()
    weights = np.asarray(check_alpha(alpha))
    kp, ki = np.reshape(kp, (-1, 1)), np.reshape(ki, (-1, 1))
    setpoint = np.asarray(setpoints, dtype=np.float64).reshape(1, -1)
    shape = np.broadcast_shapes(kp.shape, setpoint.shape)
    x, a_t, b_row, c_col = np.zeros((*shape, a.shape[0])), a.T.copy(), b[:, 0], c[0]
    y, error_last, total = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    inputs = np.zeros((*shape, weights.size + 1))  # u_t, u_{t-1} … u_{t-L}
    for _ in range(steps):
        error = setpoint - y
        u = inputs[..., 0] + kp * (error - error_last) + ki * error
        inputs[..., 1:] = inputs[..., :-1]
        inputs[..., 0] = np.clip(u, plant.u_min, plant.u_max)
        x = x @ a_t + inputs[..., :1] * b_row
        y = x @ c_col + d[0, 0] * inputs[..., 0]
        penalty = np.sqrt(np.square(inputs[..., :-1] - inputs[..., 1:]) @ weights)
        total -= np.abs(setpoint - y) + penalty
        error_last = error
    return total


def tune_pi(
    plant: PlantSpec,
    setpoints: Sequence[float] = TUNING_SETPOINTS,
    *,
    alpha: Sequence[float] = EVAL_ALPHA,
    steps: int = 200,
    starts: int = 4,
) -> PIController:
    """The PI that maximises the mean episode return of the RL reward on ``setpoints``.

    A coarse grid (scaled by the plant gain), then Nelder-Mead from the ``starts`` best
    grid points, keeping the best. The cost is piecewise smooth (``|e|`` kinks) with a
    flat valley that holds several local minima, so one start may stop in a worse one.
    The winner is re-scored through the real env with :func:`rollout_controllers`.

    Parameters
    ----------
    plant : PlantSpec
        The process, direct acting (a positive steady-state gain) or reverse acting
        (negative: the gains then come out negative, as the process gain's sign).
    setpoints : sequence of float
        Set-points of the tuning episodes [y unit], each one episode from rest.
    alpha : list of float
        Diagonal of ``Q`` of the input-increment penalty.
    steps : int >= 1
        Episode length [samples].
    starts : int >= 1
        Grid points refined locally.
    """
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
        raise ValueError(f"tune_pi starts must be an integer >= 1, got {starts!r}")
    if not setpoints:
        raise ValueError("tune_pi setpoints must hold at least one set-point, got none")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"tune_pi steps must be an integer >= 1 [samples], got {steps!r}")
    gain = plant.steady_state_gain
    if not (gain != 0 and not math.isnan(gain)):
        raise ValueError(f"tune_pi needs a plant with a non-zero gain, got gain {gain}")
    sign = math.copysign(1.0, gain)  # a reverse-acting process needs negative gains
    scale = sign if math.isinf(gain) else 1.0 / gain

    def cost(gains: np.ndarray) -> np.ndarray:
        gains = np.atleast_2d(gains)
        if np.any(sign * gains < 0):
            return np.full(len(gains), np.inf)
        returns = simulate_pi_returns(
            plant, gains[:, 0], gains[:, 1], setpoints, alpha=alpha, steps=steps
        )
        return -returns.mean(-1)

    best = _grid_then_refine(cost, scale, starts)
    controller = PIController(*best, plant.u_min, plant.u_max)
    _verify_in_env(plant, controller, setpoints, alpha, steps, -float(cost(best)[0]))
    return controller


def _grid_then_refine(
    cost: Callable[[np.ndarray], np.ndarray], scale: float, starts: int
) -> np.ndarray:
    """``(kp, ki)`` minimising ``cost``: a grid ``kp ∈ [0, 4/K]``, ``ki ∈ (0, 1/K]`` (``scale
    = 1/K``, negative for a reverse-acting process), then Nelder-Mead from its ``starts``
    best points, keeping the best result."""
    kp_grid = scale * np.linspace(0.0, 4.0, _GRID_POINTS)
    ki_grid = scale * np.linspace(1.0 / (_GRID_POINTS - 1), 1.0, _GRID_POINTS)
    grid = np.stack(np.meshgrid(kp_grid, ki_grid, indexing="ij"), -1).reshape(-1, 2)
    best_points = grid[np.argsort(cost(grid))[:starts]]
    options = {"xatol": 1e-4 * abs(scale), "fatol": 1e-6}
    refined = [
        minimize(lambda g: float(cost(g)[0]), start, method="Nelder-Mead", options=options)
        for start in best_points
    ]
    return min(refined, key=lambda result: result.fun).x


def _verify_in_env(
    plant: PlantSpec,
    controller: PIController,
    setpoints: Sequence[float],
    alpha: Sequence[float],
    steps: int,
    simulated: float,
) -> None:
    """Raise unless the env's mean return of ``controller`` matches the fast simulation."""
    env = make_eval_env(plant, tuple(setpoints), alpha=alpha, max_steps=steps)
    copies = [copy.copy(controller) for _ in setpoints]  # one state per plant copy
    rollout = rollout_controllers(env, copies)
    measured = float(episode_metrics(rollout)["return"].mean())
    if not math.isclose(measured, simulated, rel_tol=1e-3, abs_tol=1e-3):
        raise RuntimeError(
            f"tuned {controller}: env mean return {measured:.5f} differs from the "
            f"simulated {simulated:.5f}; the tuning simulation disagrees with the env"
        )


def tune_training_pi(plant: PlantSpec, setpoints: object) -> PIController:
    """The PI tuned on ``plant`` over the integers of a training set-point schedule's
    range ``[low, high]`` (:data:`TUNING_SETPOINTS` for a schedule without one)."""
    low, high = getattr(setpoints, "low", None), getattr(setpoints, "high", None)
    return tune_pi(plant, tuning_setpoints(low, high))


def recorded_gains(run_dir: Path) -> dict[str, float] | None:
    """The gains ``{"kp", "ki"}`` of the PI a training run tuned, as its ``metrics.json``
    records them (``pi``; ``comparison.pi_gains`` in runs of procrl 0.6); None without."""
    try:
        metrics = json.loads((Path(run_dir) / METRICS_FILE).read_text())
        gains = metrics.get("pi") or metrics["comparison"]["pi_gains"]
        return {"kp": float(gains["kp"]), "ki": float(gains["ki"])}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def run_pi(run_dir: Path, plant: PlantSpec, setpoints: Sequence[float]) -> PIController:
    """The PI a training run tuned on ``plant`` (its training plant), from the gains its
    ``metrics.json`` records, or, for a run that tuned none (``train.baselines=false``
    without a warm start, or not finished), :func:`tune_pi` now."""
    gains = recorded_gains(run_dir)
    if gains is None:
        return tune_pi(plant, setpoints)
    return PIController(gains["kp"], gains["ki"], plant.u_min, plant.u_max)
