"""``examples/sb3_paper.py``: a policy trained by Stable-Baselines3 on the Gymnasium
environment, wrapped in procrl's controller interface, judged by ``procrl.evaluate
controller=`` and ranked beside a procrl run and the PIs (a short training: slow)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")  # the example's dependency (procrl's dev extra)

from hydra import compose, initialize_config_dir

from procrl.files import CONF_DIR
from procrl.reports.evaluate import evaluate
from procrl.reports.ranking import rank

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "sb3_paper.py"


@pytest.mark.slow
def test_the_example_trains_is_judged_and_ranked_beside_a_run_and_the_pis(
    paper_run, tmp_path, monkeypatch
):
    trained = subprocess.run(
        [sys.executable, str(EXAMPLE), "--steps", "300", "--out", str(tmp_path / "sb3")],
        capture_output=True, text=True, timeout=600, cwd=tmp_path,
    )  # fmt: skip
    assert trained.returncode == 0, trained.stderr
    policy = tmp_path / "sb3" / "policy.zip"
    assert policy.is_file() and f"written: {policy}" in trained.stdout
    monkeypatch.setenv("PROCRL_SB3_POLICY", str(policy))
    for name, overrides in {
        "policy": [f"controller={EXAMPLE}:Policy"],
        "run": [f"run={paper_run}"],
    }.items():
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            fast = [
                "baselines.optimum=false",
                "baselines.simc=false",
                "protocol.setpoints=[[2.0],[4.0]]",
            ]
            cfg = compose("evaluate", overrides=[*overrides, *fast])
        report = evaluate(cfg, tmp_path / "evaluations" / name, overrides)
        (tmp_path / "evaluations" / name / ".hydra").mkdir()
        returns = report["controllers"][report["judged"]]["episodes"]["return"]
        assert len(returns) == 2 and np.all(np.isfinite(returns))
    entries = {e.name: e for e in rank([tmp_path / "evaluations"])}
    assert {"Policy", f"procrl ({paper_run.name})", "PI (tuned)"} <= set(entries)
    assert entries["Policy"].kind == "class" and entries["Policy"].source.endswith(":Policy")


def test_the_policy_sees_what_it_was_trained_on():
    """The example's wrapper builds the env's observation from measured samples."""
    import gymnasium

    import procrl.gym  # noqa: F401
    from procrl.gym import Observation

    env = gymnasium.make("procrl/Paper-v0").unwrapped
    rebuilt = Observation(gymnasium.make("procrl/Paper-v0").unwrapped)
    obs, info = env.reset(seed=3)
    rebuilt.reset()
    rng = np.random.default_rng(0)
    for _ in range(50):
        y = env.plant.measured[0]
        np.testing.assert_array_equal(rebuilt.observe(y=y, setpoint=info["setpoint"][0]), obs)
        u = rng.uniform(-10, 30, 1).astype(np.float32)
        rebuilt.applied(u)
        obs, _, _, _, info = env.step(u)
