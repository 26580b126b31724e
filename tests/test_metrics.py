"""The per-episode figures of a rollout."""

from __future__ import annotations

import control
import numpy as np
import pytest
import torch

from procrl.plant.env import make_eval_env
from procrl.plant.metrics import SETTLING_BAND, episode_metrics, summarize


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


def test_step_info_reads_the_same_responses_with_other_definitions(paper_plant):
    setpoints = [0.5, 2.0, 5.0]
    env = make_eval_env(paper_plant, setpoints)
    u_rest = torch.tensor(setpoints).unsqueeze(-1) * 0.14 / 0.05
    sample = [0]

    def kick(tensordict):  # 1.6 times the input at rest for 12 samples: y overshoots
        tensordict["action"] = u_rest * (1.6 if sample[0] < 12 else 1.0)
        sample[0] += 1
        return tensordict

    with torch.no_grad():
        rollout = env.rollout(200, kick, break_when_any_done=False)
    figures = episode_metrics(rollout)
    y = rollout["next", "y_true"].flatten(-2).double().numpy()
    samples = np.arange(1, y.shape[-1] + 1)
    info = [
        control.step_info(y[i], samples, final_output=sp, SettlingTimeThreshold=SETTLING_BAND)
        for i, sp in enumerate(setpoints)
    ]
    overshoot = [i["Overshoot"] / 100 for i in info]
    assert figures["overshoot"].tolist() == pytest.approx(overshoot, rel=1e-5)
    # the first sample inside the band, a fraction of the final value, against the last
    # sample outside a band of max(|sp|, 1): one sample apart from sp = 1 up, not below
    settling = [i["SettlingTime"] for i in info]
    assert figures["settling_time"].tolist() == [22.0, 26.0, 26.0]
    assert settling == [27.0, 27.0, 27.0]
    with pytest.raises(ValueError, match="truth value"):  # no final value per episode
        control.step_info(y[:, None], samples, final_output=np.array(setpoints)[:, None])
