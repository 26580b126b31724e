"""The eq. 9 window, the input history and the eq. 13 reward, against hand computation."""

from __future__ import annotations

import math

import pytest
import torch

from conftest import rollout_with_inputs
from procrl.plant.env import make_env
from procrl.plant.setpoints import FixedSetpoints
from procrl.plant.transforms import make_state_transforms

INPUTS = [3.0, -2.0, 7.0, 12.0, 5.0, 20.0, 14.0, 14.0, -4.0, 9.0]
SETPOINT = 2.0


def hand_outputs(inputs: list[float]) -> list[float]:
    """y_0 … y_n of eq. 15: y_t = 0.86 y_{t-1} + 0.05 u_{t-3}, at rest before t = 0."""
    y = [0.0]
    for t in range(1, len(inputs) + 1):
        y.append(0.86 * y[-1] + (0.05 * inputs[t - 3] if t >= 3 else 0.0))
    return y


@pytest.mark.parametrize("padding", ["same", "rest"])
def test_window_history_and_reward_equal_the_formulas(paper_plant, padding):
    d_y, d_a, alpha = 2, 3, (0.01, 0.005)
    env = make_env(
        paper_plant,
        FixedSetpoints([SETPOINT]),
        d_y=d_y,
        d_a=d_a,
        alpha=alpha,
        seed=0,
        padding=padding,
    )
    steps = rollout_with_inputs(env, torch.tensor(INPUTS).reshape(1, -1, 1))
    y = hand_outputs(INPUTS)

    def u(k: int) -> float:
        return INPUTS[k] if k >= 0 else 0.0

    def sample(k: int) -> list[float]:
        # before 0: the first sample repeated ("same", the paper's actor), or the loop at
        # rest at zero, y = 0 and e = 0 ("rest", the velocity actor's)
        if k < 0 and padding == "rest":
            return [0.0, 0.0]
        return [y[max(k, 0)], SETPOINT - y[max(k, 0)]]

    for t, td in enumerate(steps):
        # window at t: (y, sp - y) for t-2 … t, oldest first
        expected = [sample(k) for k in range(t - d_y, t + 1)]
        torch.testing.assert_close(td["window"][0], torch.tensor(expected), atol=1e-6, rtol=0)
        assert td["u_history"][0, :, 0].tolist() == pytest.approx(
            [u(k) for k in range(t - d_a, t)], abs=1e-6
        )
        increments = [u(t) - u(t - 1), u(t - 1) - u(t - 2)]
        penalty = math.sqrt(sum(a * d**2 for a, d in zip(alpha, increments, strict=True)))
        expected_reward = -(abs(SETPOINT - y[t + 1]) + penalty)
        assert td["next", "reward"].item() == pytest.approx(expected_reward, abs=1e-5)
    assert steps[-1]["next", "episode_reward"].item() == pytest.approx(
        sum(td["next", "reward"].item() for td in steps), abs=1e-4
    )


def test_reward_length_is_independent_of_the_state_d_a(paper_plant):
    """d_a = 0 or 5 with the same alpha gives the same rewards."""
    u = torch.tensor(INPUTS).reshape(1, -1, 1)
    rewards = []
    for d_a in (0, 5):
        env = make_env(paper_plant, FixedSetpoints([SETPOINT]), d_a=d_a, seed=0)
        rewards.append([td["next", "reward"].item() for td in rollout_with_inputs(env, u)])
    assert rewards[0] == pytest.approx(rewards[1])


@pytest.mark.parametrize("alpha", [[], [0.0, 0.0]])
def test_zero_q_leaves_only_the_tracking_error(paper_plant, alpha):
    env = make_env(paper_plant, FixedSetpoints([SETPOINT]), alpha=alpha, seed=0)
    steps = rollout_with_inputs(env, torch.tensor(INPUTS).reshape(1, -1, 1))
    y = hand_outputs(INPUTS)
    assert [td["next", "reward"].item() for td in steps] == pytest.approx(
        [-abs(SETPOINT - y[t + 1]) for t in range(len(INPUTS))], abs=1e-6
    )


def test_memoryless_state_is_the_current_tuple_only(paper_plant):
    env = make_env(paper_plant, FixedSetpoints([SETPOINT]), d_y=0, d_a=0, seed=0)
    steps = rollout_with_inputs(env, torch.tensor(INPUTS).reshape(1, -1, 1))
    y = hand_outputs(INPUTS)
    assert "u_history" not in steps[0]
    for t, td in enumerate(steps):
        assert td["window"].shape == (1, 1, 2)
        assert td["window"][0, 0].tolist() == pytest.approx([y[t], SETPOINT - y[t]], abs=1e-6)


@pytest.mark.parametrize(
    ("padding", "errors"),
    [("same", [[1.0] * 3, [3.0] * 3]), ("rest", [[0.0, 0.0, 1.0], [0.0, 0.0, 3.0]])],
)
def test_window_starts_anew_after_a_partial_reset(paper_plant, padding, errors):
    env = make_env(paper_plant, FixedSetpoints([1.0, 3.0]), num_envs=2, seed=0, padding=padding)
    data = env.rollout(210, break_when_any_done=False)  # truncation at 200 resets both
    after = data[:, 200]
    assert after["step_count"].squeeze(-1).tolist() == [0, 0]
    assert torch.all(after["u_history"] == 0)
    assert after["window"][:, :, 1].tolist() == errors
    if padding == "rest":  # nothing of the last episode is left in the window
        assert torch.all(after["window"][:, :2, 0] == 0)
    assert data["next", "truncated"][:, 199].all() and not data["next", "terminated"].any()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(d_y=-1, d_a=2, alpha=[0.01]), "state.d_y"),
        (dict(d_y=2, d_a=-3, alpha=[0.01]), "state.d_a"),
        (dict(d_y=1.5, d_a=2, alpha=[0.01]), "state.d_y"),
        (dict(d_y=2, d_a=2, alpha=[0.01, -0.005]), "negative"),
        (dict(d_y=2, d_a=2, alpha=[0.005, 0.01]), "increases"),
        (dict(d_y=2, d_a=2, alpha="0.01"), "reward.alpha"),
        (dict(d_y=2, d_a=2, alpha=[0.01], padding="zeros"), "window padding"),
    ],
)
def test_bad_state_or_reward_is_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_state_transforms(**kwargs)
