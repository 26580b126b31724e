"""Experience: the collector's batches, the transitions the losses read, uniform replay."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from conftest import compose_config
from procrl.config import Settings
from procrl.plant.build import make_plant
from procrl.plant.env import make_env
from procrl.plant.setpoints import FixedSetpoints, PiecewiseConstantSetpoints
from procrl.rl.data import make_collector, make_replay_buffer, reward_scale, transitions
from procrl.rl.pipeline import setup


def batch(rewards: list[float], done_at: int) -> TensorDict:
    steps = len(rewards)
    done = torch.zeros(1, steps, 1, dtype=torch.bool)
    done[0, done_at] = True  # truncated, as procrl's episodes always are
    state = torch.arange(steps, dtype=torch.float32).reshape(1, steps, 1, 1)
    return TensorDict(
        {
            "window": state,
            "u_history": state.clone(),
            "action": torch.zeros(1, steps, 1),
            "y": state.clone(),  # read by neither loss
            "next": {
                "window": state + 1,
                "u_history": state + 1,
                "reward": torch.tensor(rewards, dtype=torch.float32).reshape(1, steps, 1),
                "done": done,
                "terminated": torch.zeros_like(done),
                "truncated": done.clone(),
                "episode_reward": torch.zeros(1, steps, 1),
            },
            "collector": {"mask": torch.ones(1, steps, dtype=torch.bool)},
        },
        [1, steps],
    )


def test_transitions_keep_only_what_the_losses_read_flattened_in_order():
    stored = transitions(batch([1.0, 2.0, 3.0], done_at=2), d_a=0)
    assert stored.batch_size == torch.Size([3])
    assert set(stored.keys(True, True)) == {
        "window",
        "action",
        ("next", "window"),
        ("next", "reward"),
        ("next", "done"),
        ("next", "terminated"),
        ("next", "truncated"),
    }
    assert stored["window"].flatten().tolist() == [0.0, 1.0, 2.0]
    assert stored["next", "window"].flatten().tolist() == [1.0, 2.0, 3.0]
    assert stored["next", "reward"].flatten().tolist() == [1.0, 2.0, 3.0]
    assert stored["next", "done"].flatten().tolist() == [False, False, True]


def test_transitions_carry_the_input_history_and_scale_the_reward():
    stored = transitions(batch([1.0, -2.0], done_at=1), d_a=2, reward_scale=0.1)
    assert stored["u_history"].flatten().tolist() == [0.0, 1.0]
    assert stored["next", "u_history"].flatten().tolist() == [1.0, 2.0]
    assert stored["next", "reward"].flatten().tolist() == pytest.approx([0.1, -0.2])


@pytest.mark.parametrize(
    ("low", "high", "expected"), [(0.0, 5.0, 0.1), (46.551, 53.084, 0.5 / 6.533), (-1.0, 1.0, 0.25)]
)
def test_the_reward_scale_is_the_papers_against_the_setpoints_span(low, high, expected):
    cfg = compose_config(None, "debug=smoke")
    plant = make_plant(cfg.plant)
    assert reward_scale(None, plant, PiecewiseConstantSetpoints(low, high)) == pytest.approx(
        expected, rel=1e-12
    )
    assert reward_scale(0.3, plant, PiecewiseConstantSetpoints(low, high)) == 0.3  # as given
    assert reward_scale(None, plant, PiecewiseConstantSetpoints(2.0, 2.0)) == 0.1  # no span


def test_a_plant_with_its_own_scales_keeps_the_papers_reward_scale():
    column = make_plant(compose_config(None, "experiment=woodberry").plant)
    assert reward_scale(None, column, PiecewiseConstantSetpoints(-1.0, 1.0)) == 0.1


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [((), 0.1), (("setpoint.low=0", "setpoint.high=10"), 0.05), (("algo.reward_scale=0.5",), 0.5)],
)
def test_training_stores_rewards_scaled_by_the_derived_factor(tmp_path, overrides, expected):
    cfg = compose_config(tmp_path, "debug=smoke", *overrides)
    s = setup(cfg, Settings.from_config(cfg))
    batch = next(iter(s.collector))
    s.collector.shutdown()
    assert s.reward_scale == pytest.approx(expected, rel=1e-12)
    stored = transitions(batch, s.d_a, s.reward_scale)
    raw = batch["next", "reward"].reshape(-1)
    assert torch.allclose(stored["next", "reward"].reshape(-1), expected * raw)
    assert raw.abs().max() > 0


def test_replay_buffer_draws_batches_uniformly_and_keeps_the_newest_transitions():
    torch.manual_seed(0)
    buffer = make_replay_buffer(size=10, batch_size=4)
    buffer.extend(TensorDict({"x": torch.arange(15.0)}, [15]))  # the first 5 overwritten
    assert len(buffer) == 10
    drawn = torch.cat([buffer.sample()["x"] for _ in range(5000)])
    assert drawn.shape == (20_000,)
    assert set(drawn.tolist()) == {float(v) for v in range(5, 15)}
    share = torch.bincount(drawn.long() - 5, minlength=10).float() / drawn.numel()
    assert torch.allclose(share, torch.full((10,), 0.1), atol=0.01)


def test_collector_steps_every_copy_and_starts_with_random_inputs(paper_plant):
    env = make_env(paper_plant, FixedSetpoints([2.0, 3.0]), num_envs=2, seed=0)
    policy = TensorDictModule(
        lambda sp: torch.full_like(sp, 7.0), in_keys=["setpoint"], out_keys=["action"]
    )
    collector = make_collector(
        env, policy, frames_per_batch=8, total_frames=16, init_random_frames=8
    )
    try:
        first, second = list(collector)
    finally:
        collector.shutdown()
    assert first.batch_size == second.batch_size == torch.Size([2, 4])
    random, acting = first["action"], second["action"]
    assert (random != 7.0).all()  # uniform over the actuator range
    assert random.min() >= paper_plant.u_min and random.max() <= paper_plant.u_max
    assert (acting == 7.0).all()
