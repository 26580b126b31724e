"""Training for the model's error: the family's draws, the mismatch channel, the
asymmetric critic, and a run that uses them all, exported and run without torch."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from conftest import PAPER, built_once, rollout_with_inputs, train_and_export_here
from procrl.plant.disturbances import Disturbances
from procrl.plant.env import make_env, make_eval_env
from procrl.plant.family import PARAMETERS, PlantRandomization
from procrl.plant.lti import LTIPlant, PlantSpec
from procrl.plant.process import PLANT_KEY
from procrl.plant.setpoints import FixedSetpoints, PiecewiseConstantSetpoints
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl.plant.transforms import policy_keys
from procrl.rl.agents import dims_from_env, make_actor, make_critic
from procrl.rl.networks import NetworkSpec

NOMINAL = PlantSpec(**PAPER)
FAMILY = {"gain": [0.75, 1.25], "time_constant": [0.7, 1.3], "delay": [-1, 1]}
SETPOINTS = PiecewiseConstantSetpoints(low=0.0, high=5.0, integer=True)


def test_a_family_draws_each_range_uniformly():
    family = PlantRandomization.from_config(FAMILY, NOMINAL)
    draws = family.draw(50, torch.Generator().manual_seed(3))
    reference = torch.Generator().manual_seed(3)
    expected = (0.75 + 0.5 * torch.rand(50, generator=reference)).tolist()
    assert draws["gain"] == expected
    assert set(draws["delay"]) == {-1, 0, 1}


def test_a_range_procrl_does_not_draw_is_refused_naming_the_ranges():
    with pytest.raises(ValueError, match=r"plant\.randomize\.lean is not a range procrl draws"):
        PlantRandomization.from_config({**FAMILY, "lean": {"gain": -1.0}}, NOMINAL)


def test_the_mismatch_channel_is_y_minus_the_model_output_on_a_drifted_plant():
    spec = StructureSpec(mismatch_channel=True, predict=False)
    model = make_internal_model(NOMINAL, spec)
    drifted = NOMINAL.perturbed(gain=1.25, time_constant=0.7, delay=-1)
    setpoints = [1.0, 3.0, 5.0]
    env = make_eval_env(drifted, setpoints, max_steps=60, model=model)
    assert env.observation_spec["window"].shape[-1] == 3  # (ŷ, ê, y - ŷ)
    u = torch.linspace(0.0, 14.0, 3).reshape(3, 1, 1).expand(3, 60, 1)
    steps = rollout_with_inputs(env, u)
    for s in steps:
        ye = s["next", "ye"][:, 0]
        y, y_model = s["next", "y"], s["next", "y_model"]
        torch.testing.assert_close(ye[:, 2:3], y - y_model)
        torch.testing.assert_close(ye[:, 1:2], s["next", "setpoint"] - y + s["next", "trim"])
    final = steps[-1]["next"]
    # the drifted plant's gain is 25 % higher: the mismatch settles at 0.25 ŷ
    torch.testing.assert_close(
        final["ye"][:, 0, 2], 0.25 * final["y_model"][:, 0], atol=1e-3, rtol=1e-3
    )
    assert final["ye"][1:, 0, 2].abs().min() > 0.5
    # the numpy structure of the controller files gives the same third feature
    runtime = make_internal_model(NOMINAL, spec)
    for copy in range(3):
        runtime.reset()
        for s in steps:
            y, sp = float(s["y"][copy, 0]), setpoints[copy]
            features = runtime.features(y=y, setpoint=sp)
            assert features[2] == pytest.approx(float(s["ye"][copy, 0, 2]), abs=1e-5)
            runtime.advance(y=y, setpoint=sp, u=float(s["next", "u_last"][copy, 0]))


def test_on_the_nominal_plant_the_mismatch_channel_stays_zero():
    model = make_internal_model(NOMINAL, StructureSpec(mismatch_channel=True))
    env = make_eval_env(NOMINAL, [2.0, 4.0], max_steps=40, model=model)
    steps = rollout_with_inputs(env, torch.full((2, 40, 1), 9.0))
    assert max(float(s["next", "ye"][..., 2].abs().max()) for s in steps) < 1e-5


def test_the_mismatch_channel_is_refused_on_several_loops():
    from conftest import _column

    with pytest.raises(ValueError, match=r"structure\.mismatch_channel=false"):
        make_internal_model(_column(), StructureSpec(mismatch_channel=True))


def privileged_env(batch: int = 4):
    family = PlantRandomization.from_config(FAMILY, NOMINAL)
    return make_env(
        NOMINAL,
        SETPOINTS,
        num_envs=batch,
        randomize=family,
        seed=0,
        privileged=True,
        model=make_internal_model(NOMINAL, StructureSpec()),
    )


def test_each_copy_observes_its_own_drawn_plant():
    env = privileged_env()
    td = env.reset()
    base = env.base_env
    parameters = td[PLANT_KEY]
    assert parameters.shape == (4, PARAMETERS + 2)
    for copy in range(4):
        log_gain, log_tau, delay = parameters[copy, :PARAMETERS].tolist()
        a, b, c, d = (m[copy].T.double() for m in (base._a_t, base._b_t, base._c_t, base._d_t))
        gain = float(c @ torch.linalg.solve(torch.eye(a.shape[0], dtype=a.dtype) - a, b) + d)
        assert gain == pytest.approx(np.exp(log_gain) * NOMINAL.steady_state_gain, rel=1e-4)
        assert 0.7 <= np.exp(log_tau) <= 1.3 and delay in (-1.0, 0.0, 1.0)
        # the first response to a step comes 3 + delay samples after it
        markov = [float(c @ torch.linalg.matrix_power(a, k) @ b) for k in range(4)]
        first = next(k for k, h in enumerate(markov) if abs(h) > 1e-9)
        assert first == 2 + int(delay)  # y_{t+1} = C x_{t+1}: C A^k B answers u_{t-k}
    assert len({tuple(p.tolist()) for p in parameters}) == 4
    nominal = make_env(NOMINAL, SETPOINTS, num_envs=2, privileged=True).reset()[PLANT_KEY]
    assert torch.equal(nominal, torch.zeros(2, PARAMETERS + 2))  # the nominal plant: zeros


def test_the_loads_acting_now_are_in_the_privileged_observation():
    loads = Disturbances(output_step=0.5, output_step_time=3, input_step=1.4, input_step_time=5)
    env = LTIPlant(NOMINAL, SETPOINTS, batch_size=(2,), seed=0, privileged=True, disturbances=loads)
    steps = rollout_with_inputs(env, torch.zeros(2, 8, 1))
    loads = [s["next", PLANT_KEY][0, PARAMETERS:].tolist() for s in steps]
    assert loads[1] == [0.0, 0.0]  # t = 2
    assert loads[2] == pytest.approx([0.5, 0.0])  # t = 3: the output step is on
    assert loads[4] == pytest.approx([0.5, 1.4])  # t = 5: and the input step


def test_the_critic_reads_each_copys_own_plant_and_the_actor_none():
    env = privileged_env()
    dims = dims_from_env(env, 5.0)
    assert dims.n_plant == PARAMETERS + 2
    spec = NetworkSpec(hidden_size=8, critic_sees_plant=True)
    critic, actor = make_critic(spec, dims), make_actor(spec, dims, env)
    assert PLANT_KEY in critic.in_keys and PLANT_KEY not in actor.in_keys
    assert set(actor.in_keys) == set(policy_keys(2))
    td = env.reset()
    td["action"] = torch.full((4, 1), 3.0)
    parameters = td[PLANT_KEY].clone().requires_grad_(True)
    batch = TensorDict({k: td[k] for k in (*policy_keys(2), "action")}, batch_size=[4]).set(
        PLANT_KEY, parameters
    )
    q = critic(batch)["state_action_value"]
    (jacobian,) = torch.autograd.grad(
        q.sum(), parameters, retain_graph=True
    )  # dQ_i / dp_j is zero for i != j
    assert (jacobian.abs().sum(-1) > 0).all()  # every copy's own parameters move its Q
    for copy in range(4):
        (own,) = torch.autograd.grad(q[copy, 0], parameters, retain_graph=True)
        others = torch.cat([own[:copy], own[copy + 1 :]])
        assert own[copy].abs().sum() > 0 and torch.equal(others, torch.zeros_like(others))
    u = actor(td.exclude(PLANT_KEY))["action"]  # the actor runs without them
    assert u.shape == (4, 1)


def test_a_critic_that_sees_the_plant_is_refused_on_an_ode_plant(tmp_path, monkeypatch, capsys):
    from conftest import run_main
    from procrl.train import cli

    code, out = run_main(
        cli,
        [
            f"hydra.run.dir={tmp_path / 'run'}",
            "experiment=cstr",
            "debug=smoke",
            "network.critic_sees_plant=true",
        ],
        monkeypatch,
        capsys,
    )
    assert code == 2 and "network.critic_sees_plant=false" in out
    assert not (tmp_path / "run" / "checkpoint.pt").exists()


ROBUST_OVERRIDES = (
    *(f"plant.randomize.{k}=[{v[0]},{v[1]}]" for k, v in FAMILY.items()),
    "network.critic_sees_plant=true",
    "structure=internal_model_full",
    "structure.mismatch_channel=true",
    "env.random_output_step=0.5",
)


@pytest.fixture(scope="module")
def asymmetric_run(tmp_path_factory):
    """A smoke run over the family with the asymmetric critic and the mismatch
    channel, exported, once per test run."""
    return built_once(
        tmp_path_factory,
        "asymmetric",
        lambda run: train_and_export_here(run, *ROBUST_OVERRIDES),
    )


@pytest.mark.slow
def test_a_run_with_every_robustness_lever_ships_an_actor_that_reads_only_measurements(
    asymmetric_run,
):
    import onnx

    from procrl.rl.controller import Controller
    from procrl_runtime import OnnxController

    graph = onnx.load(asymmetric_run / "controller.onnx").graph
    inputs = {i.name: [d.dim_value for d in i.type.tensor_type.shape.dim] for i in graph.input}
    assert inputs == {"window": [1, 3, 3], "u_history": [1, 2, 1]}  # (ŷ, ê, y - ŷ) × 3
    torch_ctrl = Controller.load(asymmetric_run)
    assert torch_ctrl.model.mismatch_channel and not torch_ctrl.vector
    assert "n_plant" not in json.dumps(torch_ctrl.dims.as_dict())
    onnx_ctrl = OnnxController.load(asymmetric_run / "controller.onnx")
    assert not onnx_ctrl.vector
    drifted = NOMINAL.perturbed(gain=0.8, delay=1)
    base = LTIPlant(drifted, FixedSetpoints([3.0]), batch_size=(1,), horizon=60, seed=0)
    td = base.reset()
    for ctrl in (torch_ctrl, onnx_ctrl):
        ctrl.reset()
    for _ in range(60):
        y = float(td["y"][0, 0])
        u_torch = torch_ctrl.step(y=y, setpoint=3.0)
        u_onnx = onnx_ctrl.step(y=y, setpoint=3.0)
        assert u_onnx == pytest.approx(u_torch, abs=1e-4)
        td["action"] = torch.tensor([[u_torch]])
        td = base.step(td)["next"]


def test_the_resting_trim_steps_as_the_runtime_and_removes_an_offset_faster():
    """A low-gain plant held by a fixed input law: the trim integrates the whole error
    only while ``y`` rests at a held set-point, in the batched transform as in numpy."""
    low_gain = NOMINAL.perturbed(gain=0.75)
    schedules = [[3.0, 1.0], [4.0, 4.0]]
    trims = {}
    for rest_gain in (0.0, 0.05):
        spec = StructureSpec(trim_rest_gain=rest_gain)
        model = make_internal_model(NOMINAL, spec)
        env = make_eval_env(low_gain, schedules, hold=60, max_steps=120, model=model)
        runtime = make_internal_model(NOMINAL, spec)
        td = env.reset()
        got, expected = [], [[], []]
        runtimes = [make_internal_model(NOMINAL, spec) for _ in schedules]
        for r in runtimes:
            r.reset()
        for _ in range(120):
            # an actor that leaves a gain offset: the nominal inverse of sp + z
            target = td["setpoint"] + td["trim"]
            td["action"] = (target / NOMINAL.steady_state_gain).clamp(-10.0, 30.0)
            for copy, r in enumerate(runtimes):
                y, sp = float(td["y"][copy, 0]), float(td["setpoint"][copy, 0])
                r.features(y=y, setpoint=sp)
                expected[copy].append(r.trim)
                r.advance(y=y, setpoint=sp, u=float(td["action"][copy, 0]))
            got.append(td["trim"][:, 0].tolist())
            td = env.step(td)
            td = td["next"]
        got = np.asarray(got).T
        np.testing.assert_allclose(got, np.asarray(expected), atol=1e-5)
        trims[rest_gain] = (got, float((td["setpoint"] - td["y"]).abs().max()))
        assert runtime.trim_rest_gain == rest_gain
    banded, resting = trims[0.0], trims[0.05]
    assert np.abs(np.diff(banded[0], axis=1)).max() <= 0.05 * 0.02 + 1e-7  # capped: k_z b
    assert banded[1] > 0.5  # a quarter of set-point 4 left after 120 samples
    assert resting[1] < 0.05  # the resting trim took the offset away


def test_validation_on_the_family_scores_the_nominal_and_every_corner():
    from procrl.rl.evaluation import Evaluator

    family = PlantRandomization.from_config({"gain": [0.75, 1.25], "delay": [-1, 1]}, NOMINAL)
    corners = family.corners()
    assert len(corners) == 4
    model = make_internal_model(NOMINAL, StructureSpec())
    env = make_eval_env(NOMINAL, [1.0], model=model)
    dims = dims_from_env(env, 5.0)
    spec = NetworkSpec(hidden_size=8)
    kwargs = dict(spec=spec, dims=dims, dt=1.0, model=model)
    nominal = Evaluator(NOMINAL, **kwargs)
    on_family = Evaluator(NOMINAL, **kwargs, family_cells=corners)
    policy = make_actor(spec, dims, env)
    torch.manual_seed(0)
    report, _ = on_family.evaluate(policy)
    plain, _ = nominal.evaluate(policy)
    assert report["test"]["return"] == plain["test"]["return"]  # the test: nominal plant
    assert report["validation_nominal"]["return"] == plain["validation"]["return"]
    # the validation return is the mean over the nominal plant and the 4 corners
    per_plant = [plain["validation"]["return"]]
    for corner in corners:
        cell = NOMINAL.perturbed(**corner)
        alone = Evaluator(cell, **kwargs).evaluate(policy)[0]["validation"]["return"]
        per_plant.append(alone)
    assert report["validation"]["return"] == pytest.approx(np.mean(per_plant), rel=1e-5)
    assert len(set(np.round(per_plant, 3))) == 5  # five different plants


def test_experiment_robust_is_the_default_trained_for_the_family_with_both_levers(tmp_path):
    from conftest import compose_config

    robust = compose_config(tmp_path, "experiment=robust")
    default = compose_config(tmp_path)
    assert robust.network.critic_sees_plant and robust.structure.mismatch_channel
    assert list(robust.plant.randomize.gain) == [0.75, 1.25]
    assert list(robust.plant.randomize.time_constant) == [0.7, 1.3]
    assert list(robust.plant.randomize.delay) == [-1, 1]
    assert (robust.env.random_output_step, robust.env.random_input_step) == (0.5, 1.4)
    assert not default.network.critic_sees_plant and "mismatch_channel" not in default.structure
    assert default.plant.randomize.gain is None and default.train.validate_on == "nominal"
    # everything else is the default's: the budget, the networks, the reward
    assert robust.train.total_frames == default.train.total_frames
    assert robust.network.hidden_size == default.network.hidden_size
    assert list(robust.reward.alpha) == list(default.reward.alpha)


def test_a_list_for_the_family_is_refused_with_the_keys_to_set(tmp_path, monkeypatch, capsys):
    from conftest import run_main
    from procrl.train import cli

    code, out = run_main(
        cli,
        [f"hydra.run.dir={tmp_path / 'run'}", "debug=smoke", "plant.randomize=[-1,-1,-1]"],
        monkeypatch,
        capsys,
    )
    assert code == 2
    assert "set its keys one by one, as plant.randomize.<name>=<value>" in out
    assert not (tmp_path / "run").exists()
