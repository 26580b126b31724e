"""Learning itself: a small fixed-seed run must reach a return far above what an
untrained actor, or training with a broken critic target, scores.

The check runs the paper's actor alone (structure=none): its untrained policy is far from
tracking, so what the run ships is what it learnt (the internal model's trim would lend
an untrained actor some tracking of its own).

Calibration (seed 0, the default recipe with structure=none,
6000 frames = 30 episodes, about 90 s alone on two cores): the shipped controller scores
-20.7 on the public test (seed 1: -20.4); the untrained actor scores -269; with the
critic's bootstrap target zeroed (gamma 0) or the actor never updated the run ships -269 as well.
The threshold -30 sits far from both.
"""

from __future__ import annotations

import pytest
from torchrl.objectives import ValueEstimators

from conftest import compose_config
from procrl.rl import losses
from procrl.rl.losses import make_ddpg_loss
from procrl.rl.train import train

THRESHOLD = -30.0
BUDGET = (
    "train.total_frames=6000",
    "train.baselines=false",
    "logger=none",
    "structure=none",
)


def shipped_test_return(run_dir) -> float:
    cfg = compose_config(run_dir, *BUDGET, "train.progress=false", "seed=0")
    return train(cfg)["best"]["test"]["return"]


@pytest.mark.slow
def test_a_small_fixed_seed_run_learns_to_track(tmp_path):
    assert shipped_test_return(tmp_path) > THRESHOLD


@pytest.mark.slow
def test_the_learning_check_fails_when_the_critic_target_is_wrong(tmp_path, monkeypatch):
    def no_bootstrap(*args, **kwargs):  # gamma 0: Q' ignored, the critic learns r alone
        objective = make_ddpg_loss(*args, **kwargs)
        objective.loss.make_value_estimator(ValueEstimators.TD0, gamma=0.0)
        return objective

    monkeypatch.setattr(losses, "make_ddpg_loss", no_bootstrap)  # what algo.loss names
    assert shipped_test_return(tmp_path) < THRESHOLD - 100
