"""The per-episode figures of a rollout."""

from __future__ import annotations

import pytest
import torch

from procrl.plant.env import make_eval_env
from procrl.plant.metrics import episode_metrics, summarize


def test_steady_state_error_is_the_mean_offset_over_the_last_30_samples(paper_plant):
    env = make_eval_env(paper_plant, [1.0, 0.5])

    def hold(tensordict):  # a constant input of 2: y settles at 2 * 0.05 / 0.14
        tensordict["action"] = torch.full_like(tensordict["u_last"], 2.0)
        return tensordict

    with torch.no_grad():
        rollout = env.rollout(200, hold, break_when_any_done=False)
    figures = episode_metrics(rollout)
    settled = 2.0 * 0.05 / 0.14
    assert figures["ss_err"].tolist() == pytest.approx([1.0 - settled, settled - 0.5], rel=1e-4)
    iae = (rollout["setpoint"] - rollout["next", "y_true"]).abs().sum((-2, -1))
    assert figures["iae"].tolist() == pytest.approx(iae.tolist())
    assert figures["tv"].tolist() == pytest.approx([2.0, 2.0])  # one move from u_{-1} = 0
    assert summarize(figures)["ss_err"] == pytest.approx(0.25)  # the mean over episodes
