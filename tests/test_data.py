"""Experience: n-step returns against hand sums, through to what the buffer stores."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from procrl.data import make_multistep, make_replay_buffer, transitions, update_samples


def batch(rewards: list[float], done_at: int) -> TensorDict:
    steps = len(rewards)
    done = torch.zeros(1, steps, 1, dtype=torch.bool)
    done[0, done_at] = True  # truncated, as procrl's episodes always are
    state = torch.arange(steps, dtype=torch.float32).reshape(1, steps, 1, 1)
    return TensorDict(
        {
            "window": state,
            "action": torch.zeros(1, steps, 1),
            "next": {
                "window": state + 1,
                "reward": torch.tensor(rewards, dtype=torch.float32).reshape(1, steps, 1),
                "done": done,
                "terminated": torch.zeros_like(done),
                "truncated": done.clone(),
            },
            "collector": {"mask": torch.ones(1, steps, dtype=torch.bool)},
        },
        [1, steps],
    )


def test_three_step_returns_stop_at_the_episode_end_and_the_batch_end():
    # rewards 1..6, the episode ends after step 3 (index 3), gamma 0.5
    stored = transitions(make_multistep(3, 0.5)(batch([1, 2, 3, 4, 5, 6], 3)), d_a=0)
    expected = [1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3 + 0.25 * 4, 3 + 0.5 * 4, 4, 5 + 0.5 * 6, 6]
    assert stored["next", "reward"].flatten().tolist() == pytest.approx(expected)
    assert stored["steps_to_next_obs"].flatten().tolist() == [3, 3, 2, 1, 2, 1]
    # the bootstrap state is the one n steps on, never across the episode end
    assert stored["next", "window"].flatten().tolist() == [3, 4, 4, 4, 6, 6]


def test_one_step_is_plain_td0_and_bad_n_is_refused():
    assert make_multistep(1, 0.95) is None
    stored = transitions(batch([1.0, 2.0], 1), d_a=0)
    assert "steps_to_next_obs" not in stored.keys()  # noqa: SIM118 (TensorDict)
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match=r"algo\.n_steps"):
            make_multistep(bad, 0.95)


@pytest.mark.filterwarnings("ignore:Got conflicting batch_sizes")  # sample(20_000) on purpose
def test_prioritized_replay_draws_in_proportion_to_priority_and_weights_by_it():
    torch.manual_seed(0)
    buffer = make_replay_buffer(size=10, batch_size=4, priority_alpha=1.0, priority_beta=1.0)
    buffer.extend(TensorDict({"x": torch.arange(4.0)}, [4]))
    # new transitions all start at the same (largest) priority: uniform at first
    first = buffer.sample(20_000)
    share = torch.bincount(first["index"], minlength=4).float() / 20_000
    assert torch.allclose(share, torch.full((4,), 0.25), atol=0.02)
    buffer.update_priority(torch.arange(4), torch.tensor([1.0, 1.0, 2.0, 4.0]))
    sample = buffer.sample(20_000)
    share = torch.bincount(sample["index"], minlength=4).float() / 20_000
    assert torch.allclose(share, torch.tensor([1, 1, 2, 4]) / 8.0, atol=0.02)
    # importance weights (N P(i)) ** -beta, normalised by the largest: 1 / p_i here
    expected = torch.tensor([1.0, 1.0, 0.5, 0.25])[sample["index"]]
    assert torch.allclose(sample["priority_weight"], expected, rtol=1e-4)
    # a transition stored later enters with the largest priority seen so far (4)
    buffer.extend(TensorDict({"x": torch.tensor([9.0])}, [1]))
    share = torch.bincount(buffer.sample(20_000)["index"], minlength=5).float() / 20_000
    assert share[4] == pytest.approx(4 / 12, abs=0.02)


def test_prioritized_replay_state_survives_state_dict_and_dumps_round_trips(tmp_path):
    buffer = make_replay_buffer(size=8, batch_size=4, priority_alpha=0.6)
    buffer.extend(TensorDict({"x": torch.arange(8.0)}, [8]))
    buffer.update_priority(torch.arange(8), torch.arange(1.0, 9.0))
    restored = make_replay_buffer(size=8, batch_size=4, priority_alpha=0.6)
    restored.load_state_dict(buffer.state_dict())
    assert torch.equal(restored.sampler._priority, buffer.sampler._priority)
    buffer.dumps(tmp_path)  # TorchRL's on-disk format: storage, sampler and writer
    loaded = make_replay_buffer(size=8, batch_size=4, priority_alpha=0.6)
    loaded.loads(tmp_path)
    assert torch.equal(loaded.sampler._priority, buffer.sampler._priority)
    assert loaded.sampler._max_priority == buffer.sampler._max_priority > 1
    buffer.empty()  # back to no priorities and the initial maximum
    assert len(buffer) == 0 and buffer.sampler._priority.sum() == 0
    assert buffer.sampler._max_priority == 1.0


@pytest.mark.parametrize(("alpha", "beta"), [(-0.1, 0.4), (1.5, 0.4), (0.6, 2.0)])
def test_prioritized_replay_refuses_exponents_outside_0_1(alpha, beta):
    with pytest.raises(ValueError, match=r"algo\.priority_(alpha|beta)"):
        make_replay_buffer(size=8, batch_size=4, priority_alpha=alpha, priority_beta=beta)


def test_update_samples_draws_the_indices_of_separate_samples_in_one_go():
    buffer = make_replay_buffer(size=100, batch_size=8)
    buffer.extend(TensorDict({"x": torch.arange(50.0)}, [50]))
    torch.manual_seed(3)
    separate = [buffer.sample() for _ in range(5)]
    torch.manual_seed(3)
    together = list(update_samples(buffer, 5))
    assert len(together) == 5
    for one, other in zip(separate, together, strict=True):
        assert one.batch_size == other.batch_size == torch.Size([8])
        assert torch.equal(one["index"], other["index"])
        assert torch.equal(one["x"], other["x"])
    assert len({tuple(s["index"].tolist()) for s in together}) == 5  # not one batch 5 times
    assert list(update_samples(buffer, 0)) == []


def test_update_samples_draws_one_at_a_time_from_a_prioritized_buffer():
    torch.manual_seed(0)
    buffer = make_replay_buffer(size=10, batch_size=4, priority_alpha=1.0)
    buffer.extend(TensorDict({"x": torch.arange(4.0)}, [4]))
    samples = update_samples(buffer, 2)
    first = next(samples)
    buffer.update_priority(torch.arange(4), torch.tensor([0.0, 0.0, 0.0, 1.0]))
    second = next(samples)  # drawn after the update: the new priorities hold
    assert first.batch_size == second.batch_size == torch.Size([4])
    assert second["index"].tolist() == [3, 3, 3, 3]
