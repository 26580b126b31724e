"""The evaluator: validation and public test as one batched rollout, or two with noise."""

from __future__ import annotations

import pytest
import torch

from procrl.plant.disturbances import Disturbances
from procrl.plant.env import make_eval_env
from procrl.plant.lti import PlantSpec
from procrl.plant.metrics import episode_metrics, evaluate_policy
from procrl.plant.protocol import TEST_SETPOINTS, VALIDATION_SETPOINTS
from procrl.rl.agents import make_actor
from procrl.rl.evaluation import Evaluator
from procrl.rl.networks import Dims, NetworkSpec

PLANT = PlantSpec(num=[0.05], den=[1, -0.86, 0, 0], dt=1.0, u_min=-10.0, u_max=30.0)
DIMS = Dims(window=3, n_features=2, d_a=2, n_u=1, u_min=-10.0, u_max=30.0, y_scale=5.0)
# the evaluator builds its envs with the window padding of the spec's actor
SPECS = {
    "velocity": NetworkSpec(hidden_size=16, actor="velocity"),  # window padding "rest"
    "absolute": NetworkSpec(hidden_size=16, actor="absolute"),  # "same"
}


@pytest.fixture(params=sorted(SPECS))
def spec(request) -> NetworkSpec:
    return SPECS[request.param]


def policy(spec: NetworkSpec):
    torch.manual_seed(0)
    return make_actor(spec, DIMS, make_eval_env(PLANT, TEST_SETPOINTS))


def alone(spec: NetworkSpec, setpoints, **noise) -> list[float]:
    """Per-episode returns of the protocol's own env (what the evaluator must reproduce)."""
    env = make_eval_env(
        PLANT, setpoints, padding=spec.window_padding, disturbances=Disturbances(**noise)
    )
    rollout = evaluate_policy(env, policy(spec), 200)
    return episode_metrics(rollout)["return"].tolist()


def evaluator(spec: NetworkSpec, **noise) -> Evaluator:
    return Evaluator(PLANT, disturbances=Disturbances(**noise), spec=spec, dims=DIMS, dt=1.0)


@pytest.mark.slow
def test_without_noise_both_protocols_are_one_rollout_with_each_ones_figures(spec):
    ev = evaluator(spec)
    assert len(ev.protocol_envs) == 1
    # the training config's disturbance sample without a size disturbs nothing
    assert len(evaluator(spec, output_step_time=100).protocol_envs) == 1
    report, rollouts = ev.evaluate(policy(spec))
    assert rollouts["validation"].shape[0] == len(VALIDATION_SETPOINTS)
    assert rollouts["test"].shape[0] == len(TEST_SETPOINTS)
    assert rollouts["test"]["setpoint"][:, 0, 0].tolist() == list(TEST_SETPOINTS)
    # before the start: (y, e) = (0, 0) for the velocity actor, (0, sp) repeated otherwise
    first = rollouts["test"]["window"][:, 0]
    before = torch.zeros(len(TEST_SETPOINTS), 2, 2) if spec.actor == "velocity" else first[:, 2:]
    assert torch.equal(first[:, :2], before.expand(-1, 2, -1))
    validation = alone(spec, VALIDATION_SETPOINTS)
    assert report["validation"]["return"] == pytest.approx(sum(validation) / len(validation))
    assert report["test_episodes"]["return"] == pytest.approx(alone(spec, TEST_SETPOINTS), rel=1e-5)


@pytest.mark.slow
def test_with_measurement_noise_only_validation_is_noisy(spec):
    ev = evaluator(spec, noise_std=0.05)
    assert len(ev.protocol_envs) == 2
    report, rollouts = ev.evaluate(policy(spec))
    assert report["test_episodes"]["return"] == pytest.approx(alone(spec, TEST_SETPOINTS), rel=1e-5)
    noisy = alone(spec, VALIDATION_SETPOINTS, noise_std=0.05)
    assert report["validation"]["return"] == pytest.approx(sum(noisy) / len(noisy), rel=1e-5)
    measured = {name: r["next", "y"] - r["next", "y_true"] for name, r in rollouts.items()}
    assert measured["validation"].std() == pytest.approx(0.05, rel=0.1)
    assert measured["test"].abs().max() == 0


@pytest.mark.slow
def test_a_step_disturbance_reaches_validation_only(spec):
    ev = evaluator(spec, output_step=0.5, output_step_time=100)
    assert len(ev.protocol_envs) == 2
    report, _ = ev.evaluate(policy(spec))
    disturbed = alone(spec, VALIDATION_SETPOINTS, output_step=0.5, output_step_time=100)
    assert report["validation"]["return"] == pytest.approx(sum(disturbed) / 5, rel=1e-5)
    assert sum(disturbed) != pytest.approx(sum(alone(spec, VALIDATION_SETPOINTS)), rel=1e-3)
    assert report["test_episodes"]["return"] == pytest.approx(alone(spec, TEST_SETPOINTS), rel=1e-5)
