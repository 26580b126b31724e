"""The baselines: the optimum and the tuned PI on the public protocol, known optima, limits."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict.nn import TensorDictModule

from conftest import PAPER
from procrl.baselines.optimum import OptimalController
from procrl.baselines.pi import PIController, simulate_pi_returns, tune_pi
from procrl.baselines.reference import rollout_controllers
from procrl.baselines.simc import fit_fopdt, simc_pi
from procrl.plant.disturbances import Disturbances
from procrl.plant.env import make_eval_env
from procrl.plant.lti import PlantSpec
from procrl.plant.metrics import episode_metrics, summarize
from procrl.plant.protocol import TEST_SETPOINTS, TUNING_SETPOINTS, tuning_setpoints

PAPER_ALPHA = (0.01, 0.005)


def public_test(plant: PlantSpec, make_controller) -> dict[str, float]:
    """Mean metrics of fresh controllers on the public test protocol."""
    env = make_eval_env(plant, TEST_SETPOINTS)
    rollout = rollout_controllers(env, [make_controller() for _ in TEST_SETPOINTS])
    return summarize(episode_metrics(rollout))


def pi_like(controller: PIController):
    return lambda: PIController(controller.kp, controller.ki, controller.u_min, controller.u_max)


@pytest.fixture(scope="module")
def paper() -> PlantSpec:
    return PlantSpec(**PAPER)


@pytest.fixture(scope="module")
def tuned(paper: PlantSpec) -> PIController:
    return tune_pi(paper)


def test_rollout_controllers_is_the_env_rollout_of_the_same_policy(paper: PlantSpec) -> None:
    class Constant:
        def reset(self) -> None:
            pass

        def step(self, *, y: float, setpoint: float) -> float:
            return 2.0 * setpoint

    env = make_eval_env(paper, (1.0, 3.0), max_steps=15)
    ours = rollout_controllers(env, [Constant(), Constant()])
    module = TensorDictModule(lambda sp: 2.0 * sp, in_keys=["setpoint"], out_keys=["action"])
    reference = env.rollout(15, module, break_when_any_done=False)
    assert ours.batch_size == reference.batch_size == torch.Size([2, 15])
    assert set(ours.keys(True, True)) == set(reference.keys(True, True))
    for key in reference.keys(True, True):
        torch.testing.assert_close(ours[key], reference[key])


@pytest.mark.slow
def test_optimum_matches_the_reference_figures_on_the_public_test(paper: PlantSpec) -> None:
    means = public_test(paper, lambda: OptimalController(paper, PAPER_ALPHA, horizon=30))
    assert means["return"] == pytest.approx(-13.73, abs=0.05)
    assert means["iae"] == pytest.approx(9.30, abs=0.05)
    assert means["tv"] == pytest.approx(27.8, abs=0.1)


@pytest.mark.parametrize(
    ("den", "forced_samples"),
    [([1.0, 0.0, 0.0], 1), ([1.0, 0.0, 0.0, 0.0], 2)],  # y_{t+1} = u_{t-1}, y_{t+1} = u_{t-2}
)
@pytest.mark.parametrize("alpha", [(), PAPER_ALPHA])
def test_optimum_of_a_pure_delay_is_the_hand_computed_one(
    den: list[float], forced_samples: int, alpha: tuple[float, ...]
) -> None:
    # z^-(k+1): the first k outputs after the start are 0 whatever the input, then the
    # optimum jumps u to sp once and tracks perfectly. The jump costs sqrt(alpha_j) sp for
    # each penalised lag j, cheaper than any ramp (a ramp costs >= 1 per unit of error).
    plant = PlantSpec(num=[1.0], den=den, u_min=-10.0, u_max=30.0)
    setpoints = (1.0, 2.5, 4.0)
    env = make_eval_env(plant, setpoints, alpha=alpha, max_steps=20)
    rollout = rollout_controllers(env, [OptimalController(plant, alpha) for _ in setpoints])
    jump_cost = sum(math.sqrt(a) for a in alpha)
    expected = torch.tensor([-(forced_samples + jump_cost) * sp for sp in setpoints])
    torch.testing.assert_close(episode_metrics(rollout)["return"], expected, atol=1e-4, rtol=0)
    tracked = rollout["next", "y_true"][:, forced_samples:, 0]
    expected_y = torch.tensor(setpoints)[:, None].expand_as(tracked)
    torch.testing.assert_close(tracked, expected_y, atol=1e-4, rtol=0)


@pytest.mark.slow
def test_optimum_rejects_a_step_output_disturbance_without_offset(paper: PlantSpec) -> None:
    env = make_eval_env(
        paper, (3.0, 3.0), disturbances=Disturbances(output_step=1.0, output_step_time=100)
    )
    rollout = rollout_controllers(env, [OptimalController(paper) for _ in range(2)])
    y = rollout["next", "y_true"][0, :, 0]  # y_1 … y_200
    assert y[99] - y[98] == pytest.approx(1.0, abs=1e-3)  # the step hits at y_100
    torch.testing.assert_close(y[150:], torch.full((50,), 3.0), atol=1e-4, rtol=0)


def test_tuned_pi_matches_the_reference_return_on_the_public_test(
    paper: PlantSpec, tuned: PIController
) -> None:
    means = public_test(paper, pi_like(tuned))
    assert means["return"] == pytest.approx(-15.38, abs=0.05)


def test_tuned_pi_beats_the_reference_gains_on_the_tuning_cost(
    paper: PlantSpec, tuned: PIController
) -> None:
    # The cost valley along kp/(kp + ki) ~ 0.866 (zero on the plant pole 0.86) is flat with
    # two local minima; several starts find the deeper one, near (3.52, 0.54).
    setpoints = range(6)
    returns = simulate_pi_returns(paper, [tuned.kp, 3.74], [tuned.ki, 0.58], setpoints)
    tuned_cost, reference_cost = -returns.mean(-1)
    assert tuned_cost < reference_cost
    assert (tuned.kp, tuned.ki) == pytest.approx((3.515, 0.542), abs=0.01)


@pytest.mark.slow
def test_one_start_tuning_finds_the_reference_gains_and_figures(paper: PlantSpec) -> None:
    controller = tune_pi(paper, starts=1)  # refine the best coarse-grid point only
    assert (controller.kp, controller.ki) == pytest.approx((3.74, 0.58), abs=0.01)
    # by default on the paper's training range's integers, 0 … 5
    assert TUNING_SETPOINTS == tuning_setpoints(0.0, 5.0) == (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
    explicit = tune_pi(paper, tuning_setpoints(0.0, 5.0), starts=1)
    assert (explicit.kp, explicit.ki) == (controller.kp, controller.ki)
    means = public_test(paper, pi_like(controller))
    assert means["return"] == pytest.approx(-15.38, abs=0.05)
    assert means["iae"] == pytest.approx(11.95, abs=0.05)
    assert means["tv"] == pytest.approx(24.0, abs=0.1)


@pytest.mark.parametrize(
    ("low", "high", "expected"),
    [
        (0.0, 5.0, (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)),
        (0.5, 4.5, (1.0, 2.0, 3.0, 4.0)),  # the integers inside the range
        (-1.5, 0.0, (-1.0, 0.0)),
        (0.2, 0.8, (0.2, 0.8)),  # no integer inside: the range's ends
        (None, None, TUNING_SETPOINTS),  # range unknown
    ],
)
def test_pi_is_tuned_on_the_integers_of_the_training_range(low, high, expected) -> None:
    assert tuning_setpoints(low, high) == expected


def test_pi_simulation_agrees_with_the_env_also_when_saturated(paper: PlantSpec) -> None:
    setpoints = (1.0, 5.0)
    for kp, ki in [(3.74, 0.58), (12.0, 3.0)]:  # the second saturates at both bounds
        env = make_eval_env(paper, setpoints)
        controllers = [PIController(kp, ki, paper.u_min, paper.u_max) for _ in setpoints]
        rollout = rollout_controllers(env, controllers)
        simulated = simulate_pi_returns(paper, [kp], [ki], setpoints)[0]
        env_returns = episode_metrics(rollout)["return"].double().numpy()
        assert env_returns == pytest.approx(simulated, rel=1e-4)
    assert rollout["next", "u_last"].amax() == 30.0 and rollout["next", "u_last"].amin() == -10.0


def test_pi_first_move_kicks_with_kp_plus_ki() -> None:
    controller = PIController(2.0, 0.5, -10.0, 30.0)
    assert controller.step(y=0.0, setpoint=3.0) == pytest.approx((2.0 + 0.5) * 3.0)
    assert controller.step(y=1.0, setpoint=3.0) == pytest.approx(7.5 + 2.0 * (2 - 3) + 0.5 * 2)
    controller.reset()
    assert controller.step(y=0.0, setpoint=3.0) == pytest.approx(7.5)


def test_pi_stays_within_bounds_and_leaves_saturation_at_once() -> None:
    controller = PIController(1.0, 0.5, -10.0, 30.0)
    inputs = [controller.step(y=0.0, setpoint=5.0) for _ in range(200)]  # unreachable
    assert all(-10.0 <= u <= 30.0 for u in inputs) and inputs[-1] == 30.0
    # No integral was stored beyond the bound: the first negative error leaves it.
    after = controller.step(y=5.1, setpoint=5.0)
    assert after == pytest.approx(30.0 + 1.0 * (-0.1 - 5.0) + 0.5 * -0.1)
    inputs = [controller.step(y=50.0, setpoint=0.0) for _ in range(200)]
    assert min(inputs) == -10.0 and all(-10.0 <= u <= 30.0 for u in inputs)


def test_fopdt_fit_of_the_paper_plant_and_its_simc_gains(paper: PlantSpec) -> None:
    # 0.05 z^-3 / (1 - 0.86 z^-1) is exactly a sampled K e^{-2s} / (tau s + 1).
    tau = -1.0 / math.log(0.86)
    gain, dead_time, time_constant = fit_fopdt(paper)
    assert (gain, dead_time, time_constant) == pytest.approx((0.05 / 0.14, 2.0, tau), rel=1e-4)
    kc = tau / (0.05 / 0.14 * (2.5 + 2.5))  # θ: 2 and the hold's half period; τc = θ
    controller = simc_pi(paper)
    assert (controller.kp, controller.ki) == pytest.approx((kc, kc / tau), rel=1e-4)
    assert (controller.kp, controller.ki) == pytest.approx((3.71, 0.56), abs=0.005)


def test_bad_inputs_are_refused_naming_the_field(paper: PlantSpec) -> None:
    with pytest.raises(ValueError, match="horizon"):
        OptimalController(paper, horizon=0)
    with pytest.raises(ValueError, match="kp"):
        PIController(-1.0, 0.5, -10.0, 30.0)
    with pytest.raises(ValueError, match="ki"):
        PIController(1.0, -0.5, -10.0, 30.0)
    with pytest.raises(ValueError, match="u_min"):
        PIController(1.0, 0.5, 30.0, -10.0)
    with pytest.raises(ValueError, match="tau_c"):
        simc_pi(paper, tau_c=-1.0)
    with pytest.raises(ValueError, match="starts"):
        tune_pi(paper, starts=0)
    with pytest.raises(ValueError, match="controllers"):
        rollout_controllers(make_eval_env(paper, (1.0, 2.0)), [PIController(1, 1, -1, 1)])


@pytest.mark.slow
def test_a_runs_pi_is_the_one_its_metrics_record_else_tuned_now(paper: PlantSpec, tmp_path):
    import json

    from procrl.baselines.pi import run_pi

    (tmp_path / "metrics.json").write_text(
        json.dumps({"comparison": {"pi_gains": {"kp": 1.25, "ki": 0.5}}})
    )
    recorded = run_pi(tmp_path, paper, TUNING_SETPOINTS)
    assert (recorded.kp, recorded.ki) == (1.25, 0.5)
    assert (recorded.u_min, recorded.u_max) == (paper.u_min, paper.u_max)
    # a run that tuned its PI for the warm start only records it as "pi"
    (tmp_path / "metrics.json").write_text(json.dumps({"pi": {"kp": 2.5, "ki": 0.25}}))
    assert (run_pi(tmp_path, paper, TUNING_SETPOINTS).kp, 0.25) == (2.5, 0.25)
    unfinished = tmp_path / "unfinished"  # no metrics.json: tuned as the run would
    unfinished.mkdir()
    tuned, reference = run_pi(unfinished, paper, TUNING_SETPOINTS), tune_pi(paper)
    assert (tuned.kp, tuned.ki) == (reference.kp, reference.ki)
