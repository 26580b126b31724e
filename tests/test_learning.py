"""Learning itself: a small fixed-seed run must reach a return far above what an
untrained actor, or training with a broken critic target, scores.

The check runs the paper's actor alone (structure=none): its untrained policy is far from
tracking, so what the run ships is what it learnt (the internal model's trim would lend
an untrained actor some tracking of its own).

Calibration (the default recipe with structure=none and an LSTM of 64 units, 7000
frames = 35 episodes, 37 s beside a second run on 2 cores): the shipped controller scores
-23.6 on the public test (seed 1: -25.6); the untrained actor scores about -269. The
threshold -30 sits far from the untrained actor, and the check fails on training that
learns nothing: the mutants critic-without-bootstrap (the critic's target without Q')
and optimizer-never-steps of ``python tests/mutants.py``, which this test kills.
"""

from __future__ import annotations

import pytest

from conftest import compose_config
from procrl.rl.train import train

THRESHOLD = -30.0
BUDGET = (
    "train.total_frames=7000",
    "network.hidden_size=64",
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
