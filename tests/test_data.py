"""Experience: n-step returns against hand sums, through to what the buffer stores."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from procrl.data import make_multistep, transitions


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
