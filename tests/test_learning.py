"""Learning itself: a small fixed-seed run must reach a return far above what an
untrained actor, or training with a broken critic target, scores.

The check runs the paper's actor alone (structure=none): its untrained policy is far from
tracking, so what the run ships is what it learnt (the internal model's trim would lend
an untrained actor some tracking of its own).

Calibration (seed 0, the default recipe with structure=none,
6000 frames = 30 episodes, about 90 s alone on two cores): the shipped controller scores
-20.7 on the public test (seed 1: -20.4); the untrained actor scores -269; with the
critic's bootstrap target zeroed (gamma 0) or the optimizers never stepping the run
ships -269 as well. The threshold -30 sits far from both, and the check fails on both:
they are mutants of ``python tests/mutants.py`` (critic-without-bootstrap,
optimizer-never-steps) that this test kills.
"""

from __future__ import annotations

import pytest

from conftest import compose_config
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
