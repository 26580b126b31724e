"""The reactor's nonlinear internal model (its own right-hand side beside each copy,
batched in torch and stepped in numpy by the runtime), the random feed upsets it trains
on, and the offset-free property under each feed step."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from conftest import CSTR, compose_config, rollout_with_inputs, run_main
from procrl.config import ConfigError
from procrl.plant.build import make_plant, make_structure
from procrl.plant.cstr import cstr
from procrl.plant.disturbances import Disturbances
from procrl.plant.env import make_env
from procrl.plant.lti import PlantSpec
from procrl.plant.ode import ODEPlant, ODESpec
from procrl.plant.setpoints import FixedSetpoints, PiecewiseConstantSetpoints
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl_runtime import ODEModel, StateWindow, model_from_dict

SETPOINTS = PiecewiseConstantSetpoints(0.85, 0.91)
PAPER_PLANT = PlantSpec(num=[0.05], den=[1, -0.86, 0, 0], dt=1.0, u_min=-10.0, u_max=30.0)
LOADS = {"feed_temperature": 3.0, "feed_concentration": 0.05}


@pytest.fixture(scope="module")
def spec() -> ODESpec:
    return ODESpec(**CSTR, loads=LOADS)


def numpy_loop(model: ODEModel, ys, temperatures, setpoints, us) -> dict[str, list]:
    """The nonlinear model stepped by hand, one sample at a time, in float64: each
    sample's window features (as the runtime's ``StateWindow`` builds them), trim and
    model state."""
    model.reset()
    out = {"features": [], "trim": [], "x": []}
    for y, temperature, sp, u in zip(ys, temperatures, setpoints, us, strict=True):
        sample = StateWindow.features([y], [sp], model, [temperature])
        out["features"].append(sample)
        out["trim"].append(float(model.trim[0]))
        out["x"].append(model.x.copy())
        model.advance(y=[y], setpoint=[sp], u=[u])
    return out


@pytest.mark.parametrize("model_aux", [False, True])
def test_the_nonlinear_model_steps_as_a_numpy_loop_on_every_copy(spec, model_aux):
    """Three copies under a feed 2 K warmer from sample 10 (so y and ŷ part), with
    inputs that stair-step, swing through both bounds and sit at one: the batched torch
    model, its trim and the window's features (T measured, or the model's with
    ``model_aux``) match the runtime's numpy model sample by sample."""
    structure = StructureSpec(model="nonlinear", trim_band=2.0, model_aux=model_aux)
    model = make_internal_model(spec, structure)
    assert isinstance(model, ODEModel)
    setpoints = [0.86, 0.90, 0.88]
    load = Disturbances(load="feed_temperature", load_step=2.0, load_step_time=10)
    env = make_env(
        spec, FixedSetpoints(setpoints), num_envs=3, max_steps=60, model=model, disturbances=load
    )
    t = torch.arange(60, dtype=torch.float32)
    u = torch.stack(
        [
            torch.where(t < 30, 301.0, 296.0),
            298.5 + 5.0 * torch.sin(t / 4),  # through both bounds
            torch.full_like(t, 302.0),  # at u_max
        ]
    ).unsqueeze(-1)
    steps = rollout_with_inputs(env, u)
    mismatch = 0.0
    for c in range(3):
        ys = [float(s["y"][c, 0]) for s in steps]
        temperatures = [float(s["y_aux"][c, 0]) for s in steps]
        applied = [float(s["next", "u_last"][c, 0]) for s in steps]
        expected = numpy_loop(copy.deepcopy(model), ys, temperatures, [setpoints[c]] * 60, applied)
        features = np.stack([s["ye"][c, 0].double().numpy() for s in steps])  # (ŷ, ê, T)
        want = np.stack(expected["features"])
        np.testing.assert_allclose(features[:, :2], want[:, :2], rtol=0, atol=2e-6)
        np.testing.assert_allclose(features[:, 2], want[:, 2], rtol=2e-6)
        trim = [float(s["trim"][c, 0]) for s in steps]
        np.testing.assert_allclose(trim, expected["trim"], rtol=0, atol=2e-6)
        x_model = np.stack([s["x_model"][c].double().numpy() for s in steps])
        np.testing.assert_allclose(x_model, np.stack(expected["x"]), rtol=2e-6)
        mismatch = max(mismatch, float(np.max(np.abs(np.asarray(ys) - features[:, 0]))))
        # the temperature the window holds: the measured one, or the model's
        source = x_model[:, 1] if model_aux else np.asarray(temperatures)
        np.testing.assert_allclose(features[:, 2], source, rtol=1e-6)
    assert mismatch > 5e-3  # the load parts plant and model, so the check has teeth


def test_on_the_nominal_reactor_the_nonlinear_model_is_the_plant_and_the_linear_is_not(spec):
    """Without a load ŷ follows y to float32 rounding over a staircase across the input
    range; the linearisation at the start misses the far levels by far more."""
    u = torch.tensor([302.0, 295.0, 299.0, 301.5]).repeat_interleave(40).reshape(1, -1, 1)
    gaps = {}
    for name in ("nonlinear", "linearised"):
        model = make_internal_model(spec, StructureSpec(model=name))
        env = make_env(spec, FixedSetpoints([0.88]), num_envs=1, max_steps=160, model=model)
        steps = rollout_with_inputs(env, u)
        gaps[name] = max(abs(float(s["y"][0, 0]) - float(s["y_model"][0, 0])) for s in steps)
    assert gaps["nonlinear"] < 2e-6
    assert gaps["linearised"] > 2e-3


def test_the_runtime_model_rests_at_the_steady_state_and_reloads_from_its_record(spec):
    model = make_internal_model(spec, StructureSpec(model="nonlinear"))
    again = model_from_dict(model.as_dict())
    assert again.as_dict() == model.as_dict()
    assert model.as_dict()["rhs"] == "procrl_runtime.cstr:cstr"  # the runtime's, torch-free
    # a model recorded under procrl's name of the reactor loads the same right-hand side
    renamed = model_from_dict({**model.as_dict(), "rhs": "procrl.plant.cstr:cstr"})
    assert renamed.step_state(model.x_start, [296.0]).tolist() == (
        model.step_state(model.x_start, [296.0]).tolist()
    )
    again.rest([296.0], [0.92])
    np.testing.assert_allclose(again.x, spec.steady_state([296.0], spec.x_start), rtol=1e-9)
    assert float(again.mismatch[0]) == pytest.approx(0.92 - again.x[0])


def test_a_right_hand_side_the_runtime_cannot_run_is_refused():
    def local(x, u):  # the reactor, but not importable by name
        return cstr(x, u)

    plant = ODESpec(**{**CSTR, "rhs": local})
    with pytest.raises(ValueError, match="does not import back as the same function"):
        make_internal_model(plant, StructureSpec(model="nonlinear"))
    with pytest.raises(ValueError, match=r"plant \(PlantSpec\) is linear: set structure.model"):
        make_internal_model(PAPER_PLANT, StructureSpec(model="nonlinear"))
    with pytest.raises(ValueError, match=r"structure\.model must be one of"):
        StructureSpec(model="exact")
    with pytest.raises(ValueError, match=r"set structure\.model=nonlinear too"):
        StructureSpec(model_aux=True)


def test_random_feed_upsets_step_each_parameter_once_an_episode_per_copy(spec):
    """With u held at u0 every copy stays at its start until its own drawn samples and
    then leaves it; the sizes fill ±plant.loads, both signs, and reset draws anew."""
    upsets = Disturbances(random_loads=tuple(LOADS.items()))
    env = ODEPlant(spec, SETPOINTS, horizon=200, batch_size=(32,), seed=3, disturbances=upsets)
    steps = rollout_with_inputs(env, torch.full((32, 200, 1), 300.0))
    drawn = env._load_steps.clone()
    sizes, starts = drawn[:, :2], drawn[:, 2:]
    for k, size in enumerate(LOADS.values()):
        assert sizes[:, k].abs().max() <= size
        assert (sizes[:, k] > 0.3 * size).any() and (sizes[:, k] < -0.3 * size).any()
    assert starts.min() >= 0 and starts.max() < 200 and starts.unique().numel() > 20
    x = torch.stack([s["next", "x"] for s in steps], 1)  # x_{t+1}: [32, 200, 2]
    first = starts.min(-1).values.long()
    for c in range(32):
        before = x[c, : first[c]]
        assert torch.allclose(before, torch.tensor(spec.x_start), atol=1e-4)
        if first[c] < 190:
            assert (x[c, -1] - torch.tensor(spec.x_start)).abs()[0] > 1e-4
    env.reset()
    assert not torch.equal(env._load_steps, drawn)


def test_the_upsets_are_refused_on_a_plant_that_lists_none(tmp_path, monkeypatch, capsys):
    from procrl.train import cli

    argv = ["env.random_loads=true", "debug=smoke", "logger=none", f"run_dir={tmp_path}"]
    code, out = run_main(cli, argv, monkeypatch, capsys)
    assert code == 2 and "plant.loads" in out and "env.random_loads=false" in out
    assert "Traceback" not in out
    with pytest.raises(ValueError, match=r"plant.loads='feed_pressure' is not a parameter"):
        ODESpec(**CSTR, loads={"feed_pressure": 1.0})
    with pytest.raises(ValueError, match=r"plant.loads.feed_temperature must be a step size"):
        ODESpec(**CSTR, loads={"feed_temperature": -1.0})


class RandomLinearActor(torch.nn.Module):
    """``u = u0 - k ê / s + c (ŷ - ŷ_0) / s`` on the last sample of ``ye`` (``s``: the
    output's scale), clipped to the bounds: random gains ``k > 0`` (the sign that moves
    Ca towards its set-point) and ``c``, otherwise nothing tuned."""

    def __init__(self, generator: torch.Generator) -> None:
        super().__init__()
        self.k = 0.2 + 0.4 * torch.rand((), generator=generator)
        self.c = 0.6 * torch.rand((), generator=generator) - 0.3

    def forward(self, ye: torch.Tensor) -> torch.Tensor:
        y_model, error = ye[..., -1, 0:1], ye[..., -1, 1:2]
        u = 300.0 - self.k * error / 0.01 + self.c * (y_model - 0.8773) / 0.01
        return u.clamp(295.0, 302.0)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("load", "size", "setpoints"),  # set-points the reactor can hold under that load
    [
        ("feed_temperature", 2.0, [0.86, 0.88, 0.9]),
        ("feed_concentration", 0.035, [0.88, 0.9, 0.91]),
        ("feed_concentration", -0.035, [0.85, 0.86, 0.88]),
    ],
)
def test_the_reactor_is_offset_free_under_each_feed_step_with_a_random_actor(
    spec, load, size, setpoints
):
    """Random actors inside the nonlinear model and its trim (the default band, in the
    output's scale): under the feed step from sample 50 every loop comes to rest on its
    set-point with the input inside its bounds; without the trim the same actors keep
    an offset."""
    from tensordict.nn import TensorDictModule

    step = Disturbances(load=load, load_step=size, load_step_time=50)
    generator = torch.Generator().manual_seed(7)
    for _ in range(1):  # one draw a load: the test's 600-sample rollouts are its cost
        actor = TensorDictModule(RandomLinearActor(generator), in_keys=["ye"], out_keys=["action"])
        errors = {}
        for trim_gain in (0.1, 0.0):
            structure = StructureSpec(model="nonlinear", trim_gain=trim_gain, trim_band=5.0)
            env = make_env(
                spec,
                FixedSetpoints(setpoints),
                num_envs=3,
                max_steps=600,
                model=make_internal_model(spec, structure),
                disturbances=step,
            )
            with torch.no_grad():
                rollout = env.rollout(600, actor, break_when_any_done=False)
            tail = rollout[:, -30:]
            errors[trim_gain] = ((tail["setpoint"] - tail["y"]).abs() / 0.01).max()
            if trim_gain:
                u = tail["action"]
                assert bool(((u > 295.1) & (u < 301.9)).all())
                moved = (tail["trim"][:, -1] - tail["trim"][:, 0]).abs().max()
                assert float(moved) < 1e-4  # at rest
        assert float(errors[0.1]) < 0.01, errors  # the targets' steady state, scaled
        assert float(errors[0.0]) > 0.05, errors


def test_experiment_cstr_composes_its_model_and_upsets(tmp_path):
    """experiment=cstr: the nonlinear model with the model's T in the window, trained
    inside the band 0.02 and shipped inside 0.1; the plant lists its feed upsets."""
    cfg = compose_config(tmp_path, "experiment=cstr")
    plant = make_plant(cfg.plant)
    assert dict(plant.loads) == {"feed_temperature": 3.0, "feed_concentration": 0.05}
    shipped = make_structure(cfg.structure, plant)
    trained = make_structure(cfg.structure, plant, training=True)
    assert isinstance(shipped, ODEModel) and shipped.model_aux
    assert (shipped.trim_band, trained.trim_band) == (0.1, 0.02)
    with pytest.raises(ConfigError, match=r"structure\.model must be one of"):
        bad = compose_config(tmp_path, "experiment=cstr", "structure.model=x")
        make_structure(bad.structure, plant)


def test_the_structure_is_set_in_each_output_s_scale_on_the_column(spec):
    """The column with xB measured in tenths (its numerators, set-points and scale ×10):
    one setting of the trim gives the same trim in the outputs' scales, sample by
    sample, through the trim's band; and the paper plant's structure is its default."""
    from conftest import WOOD_BERRY
    from procrl.plant.mimo import TransferMatrix

    column = TransferMatrix(**WOOD_BERRY)
    num = [list(row) for row in WOOD_BERRY["num"]]
    num[1] = [[10 * c for c in channel] for channel in num[1]]
    tenths = TransferMatrix(**{**WOOD_BERRY, "num": num, "y_scale": [1.0, 10.0]})
    structure = StructureSpec(trim_gain=0.2, trim_band=0.05)
    u = 0.6 * torch.sin(torch.arange(60.0) / 5).reshape(1, 60, 1).expand(1, 60, 2)
    trims = []
    for plant, setpoint in ((column, [0.5, -0.4]), (tenths, [0.5, -4.0])):
        env = make_env(
            plant,
            FixedSetpoints([setpoint]),
            num_envs=1,
            max_steps=60,
            model=make_internal_model(plant, structure),
        )
        trims.append(torch.stack([s["trim"][0] for s in rollout_with_inputs(env, u)]))
    scaled = trims[1] / torch.tensor([1.0, 10.0])
    torch.testing.assert_close(scaled, trims[0], rtol=1e-5, atol=1e-6)
    changes = (trims[0][1:] - trims[0][:-1]).abs()
    assert float(changes.max()) == pytest.approx(0.2 * 0.05, rel=1e-5)  # the band bites
    default = make_internal_model(PAPER_PLANT, StructureSpec())
    assert (default.trim_gain, default.trim_band, default.mismatch_filter) == (0.05, 0.02, 0.0)
