"""Learning itself: a small fixed-seed run must reach a return far above what an
untrained actor, or training with a broken critic target, scores.

The check runs the paper's actor (network.actor=absolute, no warm start): its untrained
policy is far from tracking, so what the run ships is what it learnt. The default
velocity actor starts as a PI (the tuned one with warm_start=pi, a sluggish one without)
that already tracks, and at this budget its best controller is that start: seed 0 ships
-15.4 (warm_start=pi) or -20.4 (warm_start=null) with the critic broken or not.

Calibration (seed 0, the default recipe with network.actor=absolute and warm_start=null,
6000 frames = 30 episodes, about 25 s alone on two cores): the shipped controller scores
-20.7 on the public test (seed 1: -20.4); the untrained actor scores -269; with the
critic's bootstrap target zeroed or the actor never updated the run ships -269 as well.
The threshold -30 sits far from both.
"""

from __future__ import annotations

import pytest
import torch

from conftest import compose_config
from procrl.losses import DirectDDPGLoss
from procrl.train import train

THRESHOLD = -30.0
BUDGET = (
    "train.total_frames=6000",
    "train.baselines=false",
    "logger=none",
    "network.actor=absolute",
    "warm_start=null",
)


def shipped_test_return(run_dir) -> float:
    cfg = compose_config(run_dir, *BUDGET, "train.progress=false", "seed=0")
    return train(cfg)["best"]["test"]["return"]


@pytest.mark.slow
def test_a_small_fixed_seed_run_learns_to_track(tmp_path):
    assert shipped_test_return(tmp_path) > THRESHOLD


@pytest.mark.slow
def test_the_learning_check_fails_when_the_critic_target_is_wrong(tmp_path, monkeypatch):
    true_target = DirectDDPGLoss.target_next_value

    def no_bootstrap(self, tensordict):  # Q' ignored: the critic learns the wrong target
        return torch.zeros_like(true_target(self, tensordict))

    monkeypatch.setattr(DirectDDPGLoss, "target_next_value", no_bootstrap)
    assert shipped_test_return(tmp_path) < THRESHOLD - 100
