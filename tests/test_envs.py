"""The transformed env: specs, seeding, batch shapes, early errors."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from conftest import rollout_with_inputs
from procrl.plant.disturbances import Disturbances
from procrl.plant.env import make_env, make_eval_env, make_protocol_env
from procrl.plant.protocol import EVAL_STEPS, TEST, TEST_SETPOINTS, VALIDATION, Protocol
from procrl.plant.setpoints import PiecewiseConstantSetpoints
from procrl.plant.transforms import InputIncrementPenalty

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
    noise = Disturbances(noise_std=noise_std)
    env = make_env(plant, PAPER_SETPOINTS, num_envs=16, disturbances=noise, seed=seed)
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
    assert env.rollout(300, break_when_any_done=True).shape == (len(TEST_SETPOINTS), EVAL_STEPS)


def test_eval_env_follows_a_setpoint_change_schedule(paper_plant):
    env = make_eval_env(paper_plant, [[1.0, 3.0], [2.0, 0.5]], hold=100)
    rollout = env.rollout(200, break_when_any_done=False)
    setpoint = rollout["setpoint"][..., 0]
    assert setpoint[:, 99].tolist() == [1.0, 2.0] and setpoint[:, 100].tolist() == [3.0, 0.5]


def penalty_alpha(env) -> list[float]:
    found = [t for t in env.transform if isinstance(t, InputIncrementPenalty)]
    return found[0].alpha.flatten().tolist() if found else []


@pytest.mark.parametrize("protocol", [TEST, VALIDATION], ids=["test", "validation"])
def test_protocol_env_has_one_copy_per_setpoint_of_its_protocol(paper_plant, protocol):
    env = make_protocol_env(paper_plant, protocol, d_y=2, d_a=2)
    assert env.reset()["setpoint"].squeeze(-1).tolist() == list(protocol.setpoints)
    assert env.rollout(300).shape == (len(protocol.setpoints), protocol.steps)
    assert penalty_alpha(env) == pytest.approx(list(protocol.alpha))


def test_protocol_env_is_the_eval_env_of_the_protocols_fields(paper_plant):
    protocol = Protocol(
        name="noisy",
        setpoints=[[1.0, 3.0], [2.0, 0.5]],
        hold=10,
        steps=20,
        alpha=[0.02],
        noise_std=0.1,
        disturbance_size=0.5,
        disturbance_time=5,
        figure_episodes=[1],
    )
    ours = make_protocol_env(paper_plant, protocol, d_y=1, d_a=1, seed=7)
    theirs = make_eval_env(
        paper_plant,
        protocol.setpoints,
        hold=10,
        d_y=1,
        d_a=1,
        alpha=[0.02],
        max_steps=20,
        disturbances=Disturbances(noise_std=0.1, output_step=0.5, output_step_time=5),
        seed=7,
    )
    u = torch.full((2, 20, 1), 3.0)
    a, b = rollout_with_inputs(ours, u), rollout_with_inputs(theirs, u)
    assert len(a) == len(b) == 20 and bool(a[-1]["next", "truncated"].all())
    assert not bool(a[-2]["next", "truncated"].any())
    for key in (("next", "y"), ("next", "y_true"), ("next", "reward"), "setpoint"):
        assert torch.equal(torch.stack([s[key] for s in a]), torch.stack([s[key] for s in b]))
    y, y_true = a[3]["next", "y"], a[3]["next", "y_true"]
    assert not torch.equal(y, y_true)  # the measurement noise reaches the env
    assert a[10]["setpoint"].squeeze(-1).tolist() == [3.0, 0.5]  # the schedule's hold
    assert ours.reset()["window"].shape == (2, 2, 2)
    assert penalty_alpha(ours) == pytest.approx([0.02])
    calm = replace(protocol, disturbance_size=0.0)
    c = rollout_with_inputs(make_protocol_env(paper_plant, calm, d_y=1, d_a=1, seed=7), u)
    shift = torch.stack(
        [s["next", "y_true"] - o["next", "y_true"] for s, o in zip(a, c, strict=True)]
    )
    assert shift[:4].abs().max() == 0  # y_1 … y_4 before the step at sample 5
    torch.testing.assert_close(shift[4:], torch.full_like(shift[4:], 0.5))
