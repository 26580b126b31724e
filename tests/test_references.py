"""The references of a plant with several loops or a nonlinear one: the decentralised PI
and the receding-horizon optimum, each against an independent computation."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from scipy.optimize import minimize

from conftest import CSTR, PAPER, WOOD_BERRY
from procrl.baselines.decentralised import DecentralisedPI, pi_returns, tune_decentralised_pi
from procrl.baselines.mpc import RecedingHorizon
from procrl.baselines.optimum import OptimalController
from procrl.baselines.reference import rollout_controllers
from procrl.plant.cstr import cstr
from procrl.plant.disturbances import Disturbances
from procrl.plant.env import make_eval_env
from procrl.plant.lti import PlantSpec
from procrl.plant.metrics import episode_metrics
from procrl.plant.mimo import TransferMatrix
from procrl.plant.ode import ODESpec, rk4
from procrl_runtime import PIController

SETPOINTS = [[0.5, -0.5], [-0.5, 0.5]]


@pytest.fixture(scope="module")
def column() -> TransferMatrix:
    return TransferMatrix(**WOOD_BERRY)


def test_the_decentralised_pi_moves_as_computed_by_hand():
    pi = DecentralisedPI([(0, 0), (1, 1)], [0.5, -0.1], [0.05, -0.01], [-1, -1], [1, 1], [0, 0])
    u0 = pi.step(y=[0.0, 0.0], setpoint=[0.4, -0.2])
    # e = (0.4, -0.2): u = 0 + kp e + ki e (e_{-1} = 0)
    np.testing.assert_allclose(u0, [0.55 * 0.4, -0.11 * -0.2])
    u1 = pi.step(y=[0.1, 0.1], setpoint=[0.4, -0.2])
    # e = (0.3, -0.3): u += kp (e - e_last) + ki e
    np.testing.assert_allclose(
        u1, [0.22 + 0.5 * -0.1 + 0.05 * 0.3, 0.022 - 0.1 * -0.1 - 0.01 * -0.3]
    )
    pi.step(y=[-9.0, 9.0], setpoint=[0.4, -0.2])
    np.testing.assert_allclose(pi._u_last, [1.0, 1.0])  # clipped, no windup beyond


def test_one_loop_of_the_decentralised_pi_is_the_siso_pi():
    single = TransferMatrix(
        num=[[[0.05]]],
        den=[[[1, -0.86, 0, 0]]],
        dt=1.0,
        sample_time=None,
        u_min=[-10.0],
        u_max=[30.0],
    )
    env = make_eval_env(single, [1.0, 3.0], d_y=0, d_a=0)
    loop = DecentralisedPI([(0, 0)], [3.5], [0.54], [-10.0], [30.0], [0.0])
    siso = PIController(3.5, 0.54, -10.0, 30.0)
    ours = rollout_controllers(env, [copy.deepcopy(loop) for _ in range(2)])
    reference = rollout_controllers(env, [copy.deepcopy(siso) for _ in range(2)])
    assert torch.equal(ours["next", "u_last"], reference["next", "u_last"])


def test_the_batched_tuning_rollout_scores_as_the_controller_objects(column):
    kp, ki = np.array([[0.6, -0.06], [0.2, -0.02]]), np.array([[0.06, -0.012], [0.01, -0.002]])
    batched = pi_returns(column, [(0, 0), (1, 1)], kp, ki, SETPOINTS)
    env = make_eval_env(column, SETPOINTS, d_y=0, d_a=0)
    for row in range(2):
        pis = [
            DecentralisedPI([(0, 0), (1, 1)], kp[row], ki[row], [-1, -1], [1, 1], [0, 0])
            for _ in SETPOINTS
        ]
        rollout = rollout_controllers(env, pis)
        expected = float(episode_metrics(rollout)["return"].mean())
        assert batched[row] == pytest.approx(expected, rel=1e-5)


@pytest.mark.slow
def test_the_column_pi_is_tuned_with_the_channel_signs(column):
    pi = tune_decentralised_pi(column, SETPOINTS)
    assert pi.kp[0] > 0 and pi.ki[0] > 0 and pi.kp[1] < 0 and pi.ki[1] < 0
    tuned = pi_returns(column, pi.pairs, pi.kp[None], pi.ki[None], SETPOINTS)[0]
    detuned = pi_returns(column, pi.pairs, 0.5 * pi.kp[None], 0.5 * pi.ki[None], SETPOINTS)[0]
    bolder = pi_returns(column, pi.pairs, 1.5 * pi.kp[None], 1.5 * pi.ki[None], SETPOINTS)[0]
    assert tuned > detuned and tuned > bolder


def test_one_output_of_the_optimum_is_the_siso_optimum():
    """A 1×1 matrix through the uncondensed program gives the inputs of the condensed
    SISO optimum (built independently) over an episode."""
    single = TransferMatrix(
        num=[[[0.05]]],
        den=[[[1, -0.86, 0, 0]]],
        dt=1.0,
        sample_time=None,
        u_min=[-10.0],
        u_max=[30.0],
    )
    env = make_eval_env(single, [3.0], d_y=0, d_a=0, max_steps=60)
    ours = rollout_controllers(env, [RecedingHorizon(single, horizon=20)])
    reference = rollout_controllers(env, [OptimalController(PlantSpec(**PAPER), horizon=20)])
    torch.testing.assert_close(
        ours["next", "u_last"], reference["next", "u_last"], atol=2e-3, rtol=0
    )
    returns = [float(episode_metrics(r)["return"]) for r in (ours, reference)]
    assert returns[0] == pytest.approx(returns[1], abs=1e-3)


@pytest.mark.slow
def test_the_column_optimum_is_offset_free_under_an_output_step(column):
    disturbances = Disturbances(output_step=0.3, output_step_time=60)
    env = make_eval_env(
        column, [[0.5, -0.5]], d_y=0, d_a=0, max_steps=150, disturbances=disturbances
    )
    rollout = rollout_controllers(env, [RecedingHorizon(column, horizon=25)])
    error = (rollout["setpoint"] - rollout["next", "y_true"])[0, -20:].abs()
    assert float(error.max()) < 1e-3


def nonlinear_cost(spec: ODESpec, x0, u_past, plan: np.ndarray, setpoint: float) -> float:
    """The optimum's cost of a plan, simulated with the nonlinear model (float64)."""
    x = torch.tensor([x0], dtype=torch.float64)
    inputs = np.r_[u_past, plan]
    total = 0.0
    for k, u in enumerate(plan):
        x = rk4(spec.rhs, x, torch.tensor([[u]], dtype=torch.float64), 0.1, spec.substeps)
        total += abs(setpoint - float(x[0, 0])) / 0.01
        moves = np.diff(inputs[k : k + 3])[::-1] / 7.0  # most recent first
        total += float(np.sqrt(0.01 * moves[0] ** 2 + 0.005 * moves[1] ** 2))
    return total


@pytest.mark.slow
def test_the_reactor_optimum_meets_the_nonlinear_problem():
    """The first plan of the sequential convex programming is a local optimum of the
    exact nonlinear cost: Powell's search, started there, finds nothing better."""
    spec = ODESpec(**CSTR)
    mpc = RecedingHorizon(spec, horizon=12)
    mpc.step(y=spec.x_start[0], setpoint=0.86)
    plan = mpc._plan[:, 0]
    cost = nonlinear_cost(spec, spec.x_start, [300.0, 300.0], plan, 0.86)
    search = minimize(
        lambda v: nonlinear_cost(spec, spec.x_start, [300.0, 300.0], np.clip(v, 295, 302), 0.86),
        plan,
        method="Powell",
        options={"xtol": 1e-4, "ftol": 1e-9, "maxfev": 4000},
    )
    assert search.fun >= cost - 1e-4 * abs(cost)
    far = nonlinear_cost(spec, spec.x_start, [300.0, 300.0], np.full(12, 300.0), 0.86)
    assert cost < far  # and the plan does move the reactor


def test_a_decentralised_pi_holds_the_reactor_at_its_start():
    spec = ODESpec(**{**CSTR, "rhs": cstr})
    env = make_eval_env(spec, [spec.x_start[0]], d_y=0, d_a=0, max_steps=30)
    pi = DecentralisedPI([(0, 0)], [-100.0], [-10.0], [295.0], [302.0], [300.0])
    rollout = rollout_controllers(env, [pi])
    assert torch.allclose(rollout["next", "u_last"], torch.tensor(300.0), atol=0.05)
