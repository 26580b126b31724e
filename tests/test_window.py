"""The runtime's StateWindow against the TorchRL transforms that build the state in training."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.envs.utils import step_mdp

from procrl.plant.disturbances import Disturbances
from procrl.plant.env import make_env
from procrl.plant.setpoints import SetpointSequences
from procrl.plant.transforms import U_HISTORY_KEY, WINDOW_KEY
from procrl_runtime import StateWindow

INPUTS = [3.0, -2.0, 7.0, 12.0, 5.0, 20.0, 14.0, 14.0, -4.0, 9.0, 25.0, 0.0]
D_Y = 3


@pytest.mark.parametrize("padding", ["rest", "same"])
@pytest.mark.parametrize("d_a", [0, 2])
def test_the_window_and_the_past_inputs_are_the_envs_at_every_step(paper_plant, padding, d_a):
    """Fed the env's measurements, set-points and inputs, the window and the past inputs
    are the env's observation, bit for bit, from the reset on: the padding before the
    start, oldest first, through a set-point change and measurement noise."""
    env = make_env(
        paper_plant,
        SetpointSequences([[2.0, -1.5]], hold=6),
        d_y=D_Y,
        d_a=d_a,
        alpha=[],
        disturbances=Disturbances(noise_std=0.05),
        seed=0,
        padding=padding,
    )
    state = StateWindow(D_Y + 1, d_a, padding)
    td = env.reset()
    for u in [*INPUTS, None]:
        state.push(y=float(td["y"][0, 0]), setpoint=float(td["setpoint"][0, 0]))
        np.testing.assert_array_equal(state.window, td[WINDOW_KEY].numpy())
        if d_a:
            np.testing.assert_array_equal(state.u_history, td[U_HISTORY_KEY].numpy())
        else:
            assert U_HISTORY_KEY not in td and state.u_history.shape == (1, 0, 1)
        if u is None:
            break
        td["action"] = torch.tensor([[u]])
        td = step_mdp(env.step(td))
        state.record(u)


def test_reset_and_resume_start_the_window_anew():
    state = StateWindow(3, 2, "rest")
    for y, u in ((0.5, 4.0), (1.0, 6.0), (1.5, 8.0)):
        state.push(y=y, setpoint=2.0)
        state.record(u)
    assert state.u_history[0, :, 0].tolist() == [6.0, 8.0]
    state.reset()
    state.push(y=1.0, setpoint=2.0)
    assert state.window[0].tolist() == [[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]
    assert state.u_history[0, :, 0].tolist() == [0.0, 0.0]
    same = StateWindow(3, 0, "same")
    same.push(y=1.0, setpoint=2.0)
    assert same.window[0].tolist() == [[1.0, 1.0]] * 3
    state.resume(y=1.5, setpoint=2.0, u=7.0)
    assert state.window[0].tolist() == [[1.5, 0.5]] * 3
    assert state.u_history[0, :, 0].tolist() == [7.0, 7.0]
    state.push(y=2.0, setpoint=2.0)  # no padding after a resume: the window moves on
    assert state.window[0].tolist() == [[1.5, 0.5], [1.5, 0.5], [2.0, 0.0]]


def test_an_unknown_padding_is_refused():
    with pytest.raises(ValueError, match=r"window_padding must be one of \('rest', 'same'\)"):
        StateWindow(3, 2, "zeros")
