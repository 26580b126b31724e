"""The transformed env: specs, seeding, batch shapes, early errors."""

from __future__ import annotations

import pytest
import torch
from conftest import rollout_with_inputs
from torchrl.envs.utils import check_env_specs

from procrl.envs import TEST_SETPOINTS, make_env, make_eval_env
from procrl.setpoints import PiecewiseConstantSetpoints

PAPER_SETPOINTS = PiecewiseConstantSetpoints(0, 5, integer=True)


@pytest.mark.parametrize("num_envs", [1, 64])
@pytest.mark.parametrize(("d_y", "d_a"), [(2, 2), (0, 0), (5, 1)])
def test_check_env_specs_passes_for_the_transformed_env(paper_plant, num_envs, d_y, d_a):
    env = make_env(paper_plant, PAPER_SETPOINTS, num_envs=num_envs, d_y=d_y, d_a=d_a, seed=0)
    check_env_specs(env)
    td = env.reset()
    assert td["window"].shape == (num_envs, d_y + 1, 2)
    if d_a:
        assert td["u_history"].shape == (num_envs, d_a, 1)


def rollout_setpoints(plant, seed, noise_std=0.1):
    env = make_env(plant, PAPER_SETPOINTS, num_envs=16, noise_std=noise_std, seed=seed)
    steps = rollout_with_inputs(env, torch.full((16, 5, 1), 4.0))
    return torch.stack([td["next", "y"] for td in steps]), steps[0]["setpoint"]


def test_same_seed_gives_the_same_rollout_and_other_seeds_other_setpoints(paper_plant):
    y_a, sp_a = rollout_setpoints(paper_plant, seed=3)
    y_b, sp_b = rollout_setpoints(paper_plant, seed=3)
    y_c, sp_c = rollout_setpoints(paper_plant, seed=4)
    assert torch.equal(y_a, y_b) and torch.equal(sp_a, sp_b)
    assert not torch.equal(sp_a, sp_c) and not torch.equal(y_a, y_c)


def test_eval_env_gives_one_copy_per_test_setpoint(paper_plant):
    env = make_eval_env(paper_plant)
    td = env.reset()
    assert td["setpoint"].squeeze(-1).tolist() == list(TEST_SETPOINTS)
    assert env.rollout(300, break_when_any_done=True).shape == (len(TEST_SETPOINTS), 200)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [(dict(num_envs=0), "env.num_envs"), (dict(max_steps=0), "env.max_steps")],
)
def test_bad_env_arguments_are_refused(paper_plant, kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_env(paper_plant, PAPER_SETPOINTS, **kwargs)


def test_eval_env_follows_a_setpoint_change_schedule(paper_plant):
    env = make_eval_env(paper_plant, [[1.0, 3.0], [2.0, 0.5]], hold=100)
    rollout = env.rollout(200, break_when_any_done=False)
    setpoint = rollout["setpoint"][..., 0]
    assert setpoint[:, 99].tolist() == [1.0, 2.0] and setpoint[:, 100].tolist() == [3.0, 0.5]
