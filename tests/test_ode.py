"""The ODE plant (the CSTR): its start, the batched RK4 against scipy's solve_ivp, the
linearisation, the reachable range, and the refusals of an ODE that cannot be stepped."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp
from torchrl.envs.utils import check_env_specs

from conftest import CSTR, compose_config, rollout_with_inputs, run_main
from procrl.config import ConfigError, build
from procrl.plant.build import check_setpoint_range, window_normalisation
from procrl.plant.cstr import cstr
from procrl.plant.disturbances import Disturbances
from procrl.plant.env import make_env
from procrl.plant.ode import ODEPlant, ODESpec, rk4
from procrl.plant.setpoints import FixedSetpoints, PiecewiseConstantSetpoints

SETPOINTS = PiecewiseConstantSetpoints(0.85, 0.91)


@pytest.fixture(scope="module")
def spec() -> ODESpec:
    return ODESpec(**CSTR)


def test_the_config_builds_the_reactor_at_its_low_temperature_steady_state(tmp_path):
    spec = build(compose_config(tmp_path, "plant=cstr").plant)
    ca, temperature = spec.x_start
    assert ca == pytest.approx(0.8773, abs=1e-4) and temperature == pytest.approx(324.48, abs=0.01)
    np.testing.assert_allclose(spec.derivative(spec.x_start, [300.0]), 0.0, atol=1e-9)


def test_the_batched_rk4_follows_solve_ivp(spec):
    steps = 60
    levels = torch.tensor([[302.0, 296.0, 300.5], [295.0, 301.0, 298.0], [299.0, 299.0, 302.0]])
    u = levels.repeat_interleave(20, dim=1).unsqueeze(-1)  # [3 copies, 60, 1], staircases
    env = ODEPlant(spec, SETPOINTS, horizon=steps, batch_size=(3,), seed=0)
    steps_td = rollout_with_inputs(env, u)
    states = torch.stack([td["next", "x"] for td in steps_td], dim=1).double().numpy()
    for copy in range(3):
        x = np.asarray(spec.x_start)
        for k in range(steps):
            tc = float(u[copy, k, 0])
            solution = solve_ivp(
                lambda t, v, tc=tc: spec.derivative(v, [tc]),
                (0.0, 0.1),
                x,
                method="LSODA",
                rtol=1e-10,
                atol=1e-12,
            )
            x = solution.y[:, -1]
            # float32 over 60 samples: 2e-6 mol/L and 2e-4 K
            assert abs(states[copy, k, 0] - x[0]) < 2e-6, (copy, k)
            assert abs(states[copy, k, 1] - x[1]) < 2e-4, (copy, k)
    y = torch.stack([td["next", "y"] for td in steps_td], dim=1)
    aux = torch.stack([td["next", "y_aux"] for td in steps_td], dim=1)
    assert torch.equal(y[..., 0], torch.tensor(states[..., 0], dtype=torch.float32))
    assert torch.equal(aux[..., 0], torch.tensor(states[..., 1], dtype=torch.float32))


def test_rk4_is_fourth_order(spec):
    """Halving the step divides the error after a sample by about 2**4 (float64)."""
    x = torch.tensor([spec.x_start], dtype=torch.float64)
    u = torch.tensor([[302.0]], dtype=torch.float64)
    fine = rk4(spec.rhs, x, u, 0.5, 256)
    errors = [float((rk4(spec.rhs, x, u, 0.5, n) - fine).abs()[0, 1]) for n in (4, 8)]
    assert 12 < errors[0] / errors[1] < 20


def test_the_linearisation_predicts_a_small_step(spec):
    linear = spec.linearised()
    env = ODEPlant(spec, SETPOINTS, horizon=50, seed=0)
    steps = rollout_with_inputs(env, torch.full((50, 1), 300.2))
    ca = np.array([float(td["next", "y_true"][0]) for td in steps]) - spec.x_start[0]
    x, predicted = np.zeros(2), []
    for _ in range(50):
        x = linear.A @ x + linear.B[:, 0] * 0.2
        predicted.append((linear.C @ x)[0])
    np.testing.assert_allclose(ca, predicted, rtol=0.05, atol=2e-6)


def test_the_reachable_range_and_the_window_scales(spec):
    points = spec.operating_points()
    assert points[:, 0].min() == pytest.approx(0.8348, abs=1e-3)
    assert points[:, 0].max() == pytest.approx(0.9268, abs=1e-3)
    check_setpoint_range(spec, 0.85, 0.91)
    with pytest.raises(ConfigError, match=r"Ca reaches only \[0.8348, 0.9268\]"):
        check_setpoint_range(spec, 0.80, 0.91)
    scale, offset = window_normalisation(spec, SETPOINTS)
    assert scale[:2] == pytest.approx((0.03, 0.03)) and offset[:2] == pytest.approx((0.88, 0.0))
    assert offset[2] == pytest.approx((317.74 + 328.70) / 2, abs=0.05)  # T, centred


def test_the_env_window_holds_y_the_error_and_the_measured_temperature(spec):
    env = make_env(spec, FixedSetpoints([0.9, 0.86]), num_envs=2, d_y=2, d_a=2)
    check_env_specs(env)
    td = env.reset()
    assert td["window"].shape == (2, 3, 3)
    first = td["window"][0, -1]
    torch.testing.assert_close(
        first, torch.tensor([0.87725, 0.9 - 0.87725, 324.4754]), atol=1e-4, rtol=0
    )
    assert torch.equal(td["u_history"], torch.full((2, 2, 1), 300.0))  # at rest at u0


def test_the_penalty_starts_from_the_start_input(spec):
    """Holding u0 costs no move: the past inputs before the start are u0, not 0."""
    env = make_env(spec, FixedSetpoints([0.8773]), num_envs=1, alpha=[0.01, 0.005])
    steps = rollout_with_inputs(env, torch.full((1, 3, 1), 300.0))
    for td in steps:
        error = (0.8773 - td["next", "y_true"][0, 0]).abs() / 0.01
        torch.testing.assert_close(td["next", "reward"][0, 0], -error)


def constant_rate(x, u):
    return torch.ones_like(x)


def blowing_up(x, u, *, rate=1.0):
    return rate * x.square()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (dict(tracked=["T", "Cb"]), r"plant.tracked names 'Cb', which is not in plant.measured"),
        (dict(measured=["Ca", "P"]), r"plant.measured names 'P'"),
        (dict(rhs=constant_rate), "no steady state of the plant under u = "),
        (
            dict(x0=[0.5, 350.0]),
            r"the steady state \[0.4999, 350.0055\] under u0 = \[300.0\] is unstable",
        ),
        (dict(u0=[310.0]), r"plant.u0\[0\] = 310.0 lies outside \[295.0, 302.0\]"),
        (dict(substeps=0), "plant.substeps must be an integer >= 1"),
        (dict(rhs="cstr"), "plant.rhs must be a function"),
        (
            dict(u_min=[302.0], u_max=[295.0], u0=[300.0]),
            r"plant.u_min\[0\] = 302.0 must lie below",
        ),
        (dict(x0=[0.88]), r"plant.x0 must hold one number per state \(2\)"),
        (
            dict(rhs=functools.partial(blowing_up, rate=50.0), start="given", x0=[1.0, 1.0]),
            "the step is unstable or not finite; raise plant.substeps",
        ),
    ],
    ids=[
        "tracked",
        "measured",
        "no-steady",
        "unstable-start",
        "u0",
        "substeps",
        "rhs",
        "bounds",
        "x0",
        "unstable",
    ],
)
def test_an_ode_that_cannot_be_stepped_is_refused(change, message):
    with pytest.raises(ValueError, match=message):
        ODESpec(**{**CSTR, **change})


def test_a_state_that_leaves_the_finite_range_stops_the_episode():
    spec = ODESpec(
        **{**CSTR, "rhs": blowing_up, "start": "given", "x0": [0.05, 0.05], "sample_time": 0.5}
    )
    env = ODEPlant(spec, SETPOINTS, horizon=100, seed=0)
    fix = r"raise plant\.substeps or lower plant\.sample_time"
    with pytest.raises(FloatingPointError, match=fix):
        rollout_with_inputs(env, torch.full((100, 1), 300.0))


@pytest.mark.slow
def test_the_reactor_trains_from_the_command_line(tmp_path, monkeypatch, capsys):
    """``python -m procrl.train experiment=cstr debug=smoke`` through the command's entry
    point, in this process (the command as a process: test_train's CLI test)."""
    from procrl.train import cli

    argv = ["experiment=cstr", "debug=smoke", "logger=none", f"run_dir={tmp_path}"]
    code, out = run_main(cli, argv, monkeypatch, capsys)
    assert code == 0, out
    assert "procrl: trained" in out
    dims = torch.load(tmp_path / "controller.pt", weights_only=True)["dims"]
    assert dims["n_features"] == 3 and dims["y_offset"][0] == pytest.approx(0.88)


def test_a_load_steps_a_parameter_of_the_right_hand_side(spec):
    """A feed temperature 2 K higher from sample 20: with the input held at u0 the reactor
    settles at the steady state of the plant whose feed is 352 K."""
    hot = ODESpec(**{**CSTR, "rhs": functools.partial(cstr, feed_temperature=352.0)})
    load = Disturbances(load="feed_temperature", load_step=2.0, load_step_time=20)
    env = ODEPlant(spec, SETPOINTS, horizon=400, seed=0, disturbances=load)
    steps = rollout_with_inputs(env, torch.full((400, 1), 300.0))
    assert float(steps[19]["next", "x"][0]) == pytest.approx(spec.x_start[0], abs=1e-5)
    np.testing.assert_allclose(steps[-1]["next", "x"].double().numpy(), hot.x_start, rtol=1e-4)


def test_a_load_names_a_parameter_the_plant_has(spec):
    load = Disturbances(load="feed_pressure", load_step=1.0)
    with pytest.raises(ValueError, match=r"protocol.load='feed_pressure' is not a parameter"):
        ODEPlant(ODESpec(**{**CSTR, "rhs": functools.partial(cstr)}), SETPOINTS, disturbances=load)
    with pytest.raises(ValueError, match="needs the name of the parameter"):
        Disturbances(load_step=1.0)
