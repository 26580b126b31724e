"""The evaluator: validation and public test as one batched rollout, or two with noise."""

from __future__ import annotations

import pytest
import torch

from procrl.agents import make_actor
from procrl.envs import make_eval_env
from procrl.evaluation import Evaluator
from procrl.metrics import episode_metrics, evaluate_policy
from procrl.networks import Dims, NetworkSpec
from procrl.plant import PlantSpec
from procrl.protocol import TEST_SETPOINTS, VALIDATION_SETPOINTS

PLANT = PlantSpec(num=[0.05], den=[1, -0.86, 0, 0], dt=1.0, u_min=-10.0, u_max=30.0)
SPEC = NetworkSpec(hidden_size=16)
DIMS = Dims(window=3, n_features=2, d_a=2, n_u=1, u_min=-10.0, u_max=30.0, y_scale=5.0)


def policy():
    torch.manual_seed(0)
    return make_actor(SPEC, DIMS, make_eval_env(PLANT, TEST_SETPOINTS))


def alone(setpoints, **noise) -> list[float]:
    """Per-episode returns of the protocol's own env (what the evaluator must reproduce)."""
    rollout = evaluate_policy(make_eval_env(PLANT, setpoints, **noise), policy(), 200)
    return episode_metrics(rollout)["return"].tolist()


def evaluator(**noise) -> Evaluator:
    return Evaluator(PLANT, **noise, spec=SPEC, dims=DIMS, dt=1.0)


def test_without_noise_both_protocols_are_one_rollout_with_each_ones_figures():
    ev = evaluator()
    assert len(ev.protocol_envs) == 1
    report, rollouts = ev.evaluate(policy())
    assert rollouts["validation"].shape[0] == len(VALIDATION_SETPOINTS)
    assert rollouts["test"].shape[0] == len(TEST_SETPOINTS)
    assert rollouts["test"]["setpoint"][:, 0, 0].tolist() == list(TEST_SETPOINTS)
    validation = alone(VALIDATION_SETPOINTS)
    assert report["validation"]["return"] == pytest.approx(sum(validation) / len(validation))
    assert report["test_episodes"]["return"] == pytest.approx(alone(TEST_SETPOINTS), rel=1e-5)


def test_with_measurement_noise_only_validation_is_noisy():
    ev = evaluator(noise_std=0.05)
    assert len(ev.protocol_envs) == 2
    report, rollouts = ev.evaluate(policy())
    assert report["test_episodes"]["return"] == pytest.approx(alone(TEST_SETPOINTS), rel=1e-5)
    noisy = alone(VALIDATION_SETPOINTS, noise_std=0.05)
    assert report["validation"]["return"] == pytest.approx(sum(noisy) / len(noisy), rel=1e-5)
    measured = {name: r["next", "y"] - r["next", "y_true"] for name, r in rollouts.items()}
    assert measured["validation"].std() == pytest.approx(0.05, rel=0.1)
    assert measured["test"].abs().max() == 0


def test_a_step_disturbance_reaches_validation_only():
    ev = evaluator(disturbance_size=0.5, disturbance_time=100)
    assert len(ev.protocol_envs) == 2
    report, _ = ev.evaluate(policy())
    disturbed = alone(VALIDATION_SETPOINTS, disturbance_size=0.5, disturbance_time=100)
    assert report["validation"]["return"] == pytest.approx(sum(disturbed) / 5, rel=1e-5)
    assert sum(disturbed) != pytest.approx(sum(alone(VALIDATION_SETPOINTS)), rel=1e-3)
    assert report["test_episodes"]["return"] == pytest.approx(alone(TEST_SETPOINTS), rel=1e-5)
