"""The transfer-function matrix (Wood–Berry): every channel against python-control, the
reward's scales, the per-input bounds, and the refusals of a matrix that is not one."""

from __future__ import annotations

import control
import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from conftest import WOOD_BERRY, rollout_with_inputs, run_main
from procrl.config import ConfigError
from procrl.plant.build import check_setpoint_range
from procrl.plant.env import make_env
from procrl.plant.lti import LTIPlant, PlantSpec
from procrl.plant.mimo import TransferMatrix
from procrl.plant.setpoints import FixedSetpoints, PiecewiseConstantSetpoints

SETPOINTS = PiecewiseConstantSetpoints(-1, 1)


def independent_channel(i: int, j: int) -> control.TransferFunction:
    """Channel (i, j) sampled and delayed by python-control, without TransferMatrix."""
    continuous = control.tf(WOOD_BERRY["num"][i][j], WOOD_BERRY["den"][i][j])
    sampled = control.sample_system(continuous, 1.0, method="zoh")
    delay = WOOD_BERRY["delay"][i][j]
    return sampled * control.tf([1.0], [1.0] + [0.0] * delay, 1.0)


def responses(u: torch.Tensor) -> torch.Tensor:
    """``y_{t+1}`` ``[T, 2]`` of the Wood–Berry env under the inputs ``u`` ``[T, 2]``."""
    plant = LTIPlant(TransferMatrix(**WOOD_BERRY), SETPOINTS, horizon=u.shape[0], seed=0)
    return torch.stack([td["next", "y_true"] for td in rollout_with_inputs(plant, u)])


@pytest.mark.parametrize("j", [0, 1], ids=["reflux", "steam"])
def test_every_channel_matches_python_control(j):
    steps = 80
    u = torch.zeros(steps, 2)
    u[:, j] = -0.9 + 1.8 * torch.rand(steps, generator=torch.Generator().manual_seed(j))
    y = responses(u)
    for i in range(2):
        reference = control.forced_response(
            independent_channel(i, j), T=np.arange(steps + 1), U=np.r_[u[:, j].double(), 0.0]
        )
        np.testing.assert_allclose(y[:, i], reference.y[0, 1:], rtol=1e-4, atol=1e-4)


def test_both_inputs_superpose_and_the_dead_times_hold():
    steps = 60
    u = torch.zeros(steps, 2)
    u[:, 0], u[:, 1] = 0.5, -0.3  # steps on both inputs at t = 0
    y = responses(u).double().numpy()
    expected = np.zeros((steps, 2))
    for i, j in np.ndindex(2, 2):
        step = control.forced_response(
            independent_channel(i, j), T=np.arange(steps + 1), U=np.full(steps + 1, u[0, j])
        )
        expected[:, i] += step.y[0, 1:]
    np.testing.assert_allclose(y, expected, rtol=1e-4, atol=1e-4)
    # y_{t+1} of a step at t = 0: xD moves at t+1 = 2 (reflux: 1 sample of dead time plus
    # the hold), xB only at 4 (steam: 3 samples); reflux reaches xB after 8
    y_reflux_only = responses(torch.tensor([[0.5, 0.0]] * 12)).numpy()
    assert np.all(y_reflux_only[:1, 0] == 0) and y_reflux_only[1, 0] > 0
    assert np.all(y_reflux_only[:7, 1] == 0) and y_reflux_only[7, 1] > 0


def test_the_reflux_channel_is_the_zero_order_hold_formula():
    a = np.exp(-1 / 16.7)
    u = torch.zeros(40, 2)
    u[:, 0] = torch.linspace(-1, 1, 40)
    y = responses(u)[:, 0].numpy()
    expected, previous = [], 0.0
    for t in range(40):  # y_{t+1} = a y_t + 12.8 (1 - a) u_{t-1}
        previous = a * previous + (12.8 * (1 - a) * u[t - 1, 0].item() if t >= 1 else 0.0)
        expected.append(previous)
    np.testing.assert_allclose(y, expected, rtol=1e-5, atol=1e-5)


def test_the_matrix_gives_its_gains_bounds_and_a_valid_env():
    wb = TransferMatrix(**WOOD_BERRY)
    np.testing.assert_allclose(wb.steady_state_gain, [[12.8, -18.9], [6.6, -19.4]], rtol=1e-9)
    assert (wb.n_y, wb.n_u, wb.state_space()[0].shape) == (2, 2, (18, 18))
    assert wb.y_names == ("y1", "y2") and wb.u_names == ("u1", "u2")
    env = LTIPlant(wb, SETPOINTS, horizon=20, batch_size=(4,), seed=0)
    check_env_specs(env)
    td = env.reset()
    td["action"] = torch.tensor([[5.0, -5.0]] * 4)
    applied = env.step(td)["next", "u_last"]
    assert torch.equal(applied, torch.tensor([[1.0, -1.0]] * 4))  # each input its own bound


def test_the_reward_counts_every_output_and_input_in_its_scale():
    wb = TransferMatrix(**WOOD_BERRY, y_scale=[2.0, 0.5], u_scale=[1.0, 4.0])
    env = make_env(wb, FixedSetpoints([[0.6, -0.4]]), num_envs=1, alpha=[0.01, 0.005])
    u = torch.tensor([[0.3, -0.2], [0.1, 0.4], [0.1, 0.4]])
    steps = rollout_with_inputs(env, u.unsqueeze(0))
    history = [torch.zeros(2), torch.zeros(2)]
    for k, td in enumerate(steps):
        y = td["next", "y_true"][0]
        tracking = (0.6 - y[0]).abs() / 2.0 + (-0.4 - y[1]).abs() / 0.5
        history = [u[k], *history][:3]
        d1 = (history[0] - history[1]) / torch.tensor([1.0, 4.0])
        d2 = (history[1] - history[2]) / torch.tensor([1.0, 4.0])
        penalty = (0.01 * d1.square().sum() + 0.005 * d2.square().sum()).sqrt()
        torch.testing.assert_close(td["next", "reward"][0, 0], -(tracking + penalty))


def test_setpoints_the_column_cannot_hold_are_refused():
    wb = TransferMatrix(**WOOD_BERRY)
    check_setpoint_range(wb, -1.0, 1.0)  # needs at most 0.31 lb/min
    with pytest.raises(ConfigError, match=r"needs the steady inputs .* narrow setpoint"):
        check_setpoint_range(wb, -5.0, 5.0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (dict(num=[[[1.0], [2.0]], [[3.0]]]), "rows of different lengths"),
        (dict(den=[[[16.7, 1.0], [21.0, 1.0]]]), r"plant.den is 1×2 .* plant.num is 2×2"),
        (dict(num=[[[1.0, 2.0, 3.0], [-18.9]], [[6.6], [-19.4]]]), r"num\[0\]\[0\].*improper"),
        (dict(delay=[[1, -3], [7, 3]]), r"plant.delay\[0\]\[1\] must be an integer >= 0"),
        (dict(u_min=[-1.0]), r"plant.u_min must hold one number per input \(2\)"),
        (dict(u_min=[-1.0, 2.0]), "must lie below plant.u_max"),
        (dict(den=[[[16.7, 1.0], [-21.0, 1.0]], [[10.9, 1.0], [14.4, 1.0]]]), "unstable"),
        (dict(y_scale=[1.0, 0.0]), "plant.y_scale must hold numbers > 0"),
        (dict(num=7.0), "must be a matrix of channels"),
    ],
    ids=[
        "ragged",
        "den-shape",
        "improper",
        "delay",
        "bounds-count",
        "bounds-order",
        "unstable",
        "scale",
        "not-a-matrix",
    ],
)
def test_a_malformed_matrix_is_refused_naming_the_entry(change, message):
    with pytest.raises(ValueError, match=message):
        TransferMatrix(**{**WOOD_BERRY, **change})


def test_a_zero_channel_is_no_coupling():
    fields = {**WOOD_BERRY, "num": [[[12.8], [0.0]], [[6.6], [-19.4]]]}
    wb = TransferMatrix(**fields)
    assert wb.state_space()[0].shape == (14, 14)  # channel (0, 1) holds no state
    y = LTIPlant(wb, SETPOINTS, horizon=30, seed=0)
    steps = rollout_with_inputs(y, torch.tensor([[0.0, 1.0]] * 30))
    assert all(float(td["next", "y_true"][0]) == 0.0 for td in steps)


def test_a_siso_plant_given_a_matrix_points_to_the_matrix_plant():
    with pytest.raises(
        ValueError, match=r"procrl.plant.mimo.TransferMatrix, as in plant=woodberry"
    ):
        PlantSpec(num=[[0.05], [0.1]], den=[1, -0.86, 0, 0], dt=1.0)


@pytest.mark.slow
def test_the_column_trains_from_the_command_line(tmp_path, monkeypatch, capsys):
    """``python -m procrl.train experiment=woodberry debug=smoke`` through the command's
    entry point, in this process (the command as a process: test_train's CLI test)."""
    from procrl.train import cli

    argv = ["experiment=woodberry", "debug=smoke", "logger=none", f"run_dir={tmp_path}"]
    code, out = run_main(cli, argv, monkeypatch, capsys)
    assert code == 0, out
    assert "procrl: trained" in out
    content = torch.load(tmp_path / "controller.pt", weights_only=True)
    assert content["dims"]["n_u"] == 2 and content["dims"]["n_features"] == 4
    assert content["dims"]["u_min"] == (-1.0, -1.0)
    assert "validation return" in out


def test_an_unreachable_range_is_refused_from_the_command_line(tmp_path, monkeypatch, capsys):
    from procrl.train import cli

    argv = ["experiment=woodberry", "debug=smoke", "logger=none", "setpoint.high=8"]
    code, output = run_main(cli, [*argv, f"run_dir={tmp_path / 'run'}"], monkeypatch, capsys)
    assert code == 2, output
    assert "narrow setpoint.low/high" in output
    assert not (tmp_path / "run").exists()
