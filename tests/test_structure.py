"""The internal-model structure: the batched transform against a plain numpy loop, the
offset-free property for any actor, the config's checks and the unstable-model refusal."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from conftest import PAPER, rollout_with_inputs
from procrl.plant.env import make_eval_env
from procrl.plant.lti import PlantSpec
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl.rl.networks import Dims, NetworkSpec
from procrl_runtime import InternalModel, mismatch_smoothing

NOMINAL = PlantSpec(**PAPER)
SECOND_ORDER = PlantSpec(num=[0.1], den=[1, -1.2, 0.35], dt=1.0, u_min=-10.0, u_max=30.0)
DIMS = Dims(window=3, n_features=2, d_a=2, n_u=1, u_min=-10.0, u_max=30.0, y_scale=5.0)
SPEC = NetworkSpec(hidden_size=16, actor="absolute")
DEFAULT = StructureSpec()


def numpy_loop(model: InternalModel, ys, setpoints, us) -> dict[str, list[float]]:
    """The structure stepped by hand, one sample at a time, in float64."""
    model.reset()
    out = {"y_model": [], "shown": [], "error": [], "trim": []}
    for y, sp, u in zip(ys, setpoints, us, strict=True):
        shown, error = model.features(y=y, setpoint=sp)
        out["y_model"].append(model.y_model)
        out["shown"].append(shown)
        out["error"].append(error)
        out["trim"].append(model.trim)
        model.advance(y=y, setpoint=sp, u=u)
    return out


@pytest.mark.parametrize("predict", [False, True])
@pytest.mark.parametrize("mismatch_filter", [0.0, 4.0])
@pytest.mark.parametrize("plant", [NOMINAL, NOMINAL.perturbed(gain=1.25, delay=1), SECOND_ORDER])
def test_the_batched_transform_steps_as_a_numpy_loop_on_every_copy(plant, mismatch_filter, predict):
    """Four copies, the model of the nominal plant beside a possibly drifted one, inputs
    that sit at both bounds (the trim's anti-windup) and come off them again; the window
    with the model's output now or predicted over its dead time."""
    spec = StructureSpec(
        trim_gain=0.2, trim_band=0.3, mismatch_filter=mismatch_filter, predict=predict
    )
    model = make_internal_model(NOMINAL, spec)
    setpoints = [3.0, -2.0, 5.0, 2.0]
    env = make_eval_env(plant, setpoints, max_steps=80, model=model, d_y=2, d_a=2)
    t = torch.arange(80, dtype=torch.float32)
    u = torch.stack(
        [
            8.0 + 30 * torch.sin(t / 7),  # through both bounds
            torch.full_like(t, -10.0),  # at u_min: e < 0 pushes further until y < -2
            torch.where(t < 40, 40.0, 5.0),  # at u_max: pushing until y > 5, then off
            3.0 * torch.cos(t / 3),
        ]
    ).unsqueeze(-1)
    steps = rollout_with_inputs(env, u)
    for copy in range(4):
        ys = [float(s["y"][copy, 0]) for s in steps]
        applied = [float(s["next", "u_last"][copy, 0]) for s in steps]
        expected = numpy_loop(model, ys, [setpoints[copy]] * 80, applied)
        got_y_model = [float(s["y_model"][copy, 0]) for s in steps]
        got_shown = [float(s["ye"][copy, 0, 0]) for s in steps]
        got_error = [float(s["ye"][copy, 0, 1]) for s in steps]
        got_trim = [float(s["trim"][copy, 0]) for s in steps]
        np.testing.assert_allclose(got_y_model, expected["y_model"], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(got_shown, expected["shown"], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(got_error, expected["error"], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(got_trim, expected["trim"], rtol=1e-5, atol=1e-6)
    for copy in (1, 2):  # at a bound: frozen while the error pushes further, else moving
        trim = [float(s["trim"][copy, 0]) for s in steps]
        pushing, pulling = [], []
        for t, s in enumerate(steps[:-1]):
            u_t, e_t = float(s["next", "u_last"][copy, 0]), setpoints[copy] - float(s["y"][copy, 0])
            if u_t in (DIMS.u_min, DIMS.u_max):
                pushed = (u_t == DIMS.u_max) == (e_t > 0) and e_t != 0
                (pushing if pushed else pulling).append(trim[t + 1] - trim[t])
        assert len(pushing) >= 3 and all(change == 0.0 for change in pushing)
        assert pulling and all(change != 0.0 for change in pulling)


def test_on_the_nominal_plant_the_model_is_the_plant():
    model = make_internal_model(NOMINAL, DEFAULT)
    env = make_eval_env(NOMINAL, [3.0, 1.0], max_steps=60, model=model)
    u = 20 * torch.rand(2, 60, 1, generator=torch.Generator().manual_seed(0)) - 5
    for step in rollout_with_inputs(env, u):
        torch.testing.assert_close(step["y_model"], step["y"], rtol=1e-5, atol=1e-5)


PLANTS = {
    "nominal": NOMINAL,
    "gain x0.75": NOMINAL.perturbed(gain=0.75),
    "gain x1.25": NOMINAL.perturbed(gain=1.25),
    "slower x1.3": NOMINAL.perturbed(time_constant=1.3),
    "delay +1": NOMINAL.perturbed(delay=1),
    "delay -1": NOMINAL.perturbed(delay=-1),
}
CASES = [(3.0, 0.0, 0.0), (1.0, 0.5, 0.0), (4.5, 0.0, 1.4), (2.0, -0.5, -1.4)]


def double_actor(seed: int, scale: float):
    torch.manual_seed(seed)
    net = SPEC.make_actor(DIMS).double().eval()
    with torch.no_grad():
        for parameter in net.parameters():
            if parameter.dim() > 1:
                parameter.mul_(scale)
    return net


def settle(plants: list[PlantSpec], actor, structure: StructureSpec, steps: int = 3000):
    """Closed loops from rest in float64, one per plant and case of ``CASES``, batched
    through the actor: each plant simulated by hand (its own state space, the output and
    input steps from sample 50), the structure by :class:`InternalModel` (the nominal
    model). Returns per plant and case (``[plants, cases]``) the final error and input,
    and how much u and the trim still move at the end.
    """
    systems = [plant.state_space() for plant in plants]
    loops = len(plants) * len(CASES)
    models = [make_internal_model(NOMINAL, structure) for _ in range(loops)]
    setpoint, d_out, d_in = (np.tile(column, len(plants)) for column in zip(*CASES, strict=True))
    xs = [np.zeros((len(CASES), a.shape[0])) for a, _, _, _ in systems]
    y = np.zeros(loops)
    window = history = None
    us, trims = [], []
    for t in range(steps):
        pairs = zip(models, y, setpoint, strict=True)
        sample = [m.features(y=yi, setpoint=s) for m, yi, s in pairs]
        sample = torch.tensor(sample, dtype=torch.float64).unsqueeze(1)
        window = sample.repeat(1, DIMS.window, 1) if window is None else window
        window = torch.cat([window[:, 1:], sample], dim=1)
        if history is None:
            history = torch.zeros(loops, DIMS.d_a, 1, dtype=torch.float64)
        with torch.no_grad():
            u = actor(window, history).clamp(DIMS.u_min, DIMS.u_max)
        history = torch.cat([history[:, 1:], u.unsqueeze(1)], dim=1)
        u = u[:, 0].numpy()
        for m, yi, si, ui in zip(models, y, setpoint, u, strict=True):
            m.advance(y=yi, setpoint=si, u=ui)
        u_plant = (u + (d_in if t >= 50 else 0.0)).reshape(len(plants), len(CASES))
        outputs = []
        for k, (a, b, c, d) in enumerate(systems):
            xs[k] = xs[k] @ a.T + np.outer(u_plant[k], b[:, 0])
            outputs.append(xs[k] @ c[0] + d[0, 0] * u_plant[k])
        y = np.concatenate(outputs) + (d_out if t + 1 >= 50 else 0.0)
        us.append(u)
        trims.append([m.trim for m in models])
    tail = slice(-200, None)
    moving = np.maximum(np.ptp(us[tail], axis=0), np.ptp(trims[tail], axis=0))
    shape = (len(plants), len(CASES))
    return (setpoint - y).reshape(shape), u.reshape(shape), moving.reshape(shape)


TRIMS = {  # fast enough to settle within the simulation
    "trim": StructureSpec(trim_gain=0.5, trim_band=0.5),
    "trim-filtered": StructureSpec(trim_gain=0.2, trim_band=1.0, mismatch_filter=3.0),
    "trim-predicted": StructureSpec(trim_gain=0.5, trim_band=0.5, predict=True),
    "trim-filtered-predicted": StructureSpec(
        trim_gain=0.2, trim_band=1.0, mismatch_filter=3.0, predict=True
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("trim", sorted(TRIMS))
def test_every_rest_point_inside_the_bounds_is_on_the_setpoint_for_any_actor(trim):
    """Random actors (two seeds, weights scaled ×1 and ×3: far from any trained one),
    drifted plants and both steps: wherever the loop comes to rest with the input inside
    its bounds, |e| < 1e-6. Each actor steps every plant's loops in one batch."""
    names = sorted(PLANTS)
    rests = dict.fromkeys(names, 0)
    for seed in (0, 1):
        for scale in (1.0, 3.0):
            actor = double_actor(seed, scale)
            errors, u, moving = settle([PLANTS[n] for n in names], actor, TRIMS[trim])
            inside = (DIMS.u_min + 1e-6 < u) & (u < DIMS.u_max - 1e-6)
            at_rest = (moving < 1e-9) & inside
            for k, name in enumerate(names):
                rests[name] += int(at_rest[k].sum())
                off = np.abs(errors[k][at_rest[k]])
                assert np.all(off < 1e-6), (name, seed, scale, errors[k], moving[k])
    print(f"{trim}: loops at rest inside the bounds, of 16 per plant: {rests}")
    # loops do settle inside the bounds on every plant: the check is not vacuous
    assert all(count >= 1 for count in rests.values()), rests


def test_without_the_structure_the_same_actors_keep_an_offset():
    """The same check on the actor alone fails: the property comes from the structure."""
    actor = double_actor(0, 1.0)
    a, b, c, _ = NOMINAL.perturbed(gain=1.25).state_space()
    x, y = np.zeros(a.shape[0]), 0.0
    window = []
    history = [0.0, 0.0]
    for _ in range(600):
        sample = [y, 3.0 - y]
        window = [*(window or [sample] * 3)[1:], sample]
        with torch.no_grad():
            u = float(
                actor(
                    torch.tensor([window], dtype=torch.float64),
                    torch.tensor(history, dtype=torch.float64).reshape(1, -1, 1),
                ).clamp(-10, 30)
            )
        history = [*history[1:], u]
        x = a @ x + b[:, 0] * u
        y = float(c[0] @ x)
    assert abs(3.0 - y) > 1e-2


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        (dict(kind="imc"), "structure.kind must be one of internal_model, none"),
        (dict(trim_gain=-0.1), "structure.trim_gain must be a finite number >= 0"),
        (dict(trim_band=0), "structure.trim_band must be a finite number > 0"),
        (dict(trim_band=math.inf), "structure.trim_band must be a finite number > 0"),
        (dict(trim_gain="fast"), "structure.trim_gain must be a finite number >= 0"),
        (dict(training_mismatch_filter=-1), "structure.training_mismatch_filter must be"),
    ],
)
def test_bad_structure_settings_are_refused_naming_the_field(fields, message):
    with pytest.raises(ValueError, match=message):
        StructureSpec(**fields)


def test_an_unstable_model_is_refused_before_any_work():
    unstable = PlantSpec(num=[0.05], den=[1, -1.05], dt=1.0, allow_unstable=True)
    with pytest.raises(ValueError, match=r"needs a stable model.*structure=none"):
        make_internal_model(unstable, DEFAULT)
    assert make_internal_model(unstable, StructureSpec(kind="none")) is None


def test_the_command_line_refuses_an_unstable_model_with_one_line(tmp_path, monkeypatch, capsys):
    """With plant.allow_unstable=true the plant's warning is one line that names no source
    file (a dataclass's ``<string>:11`` or hydra's instantiate otherwise), and the
    internal model's refusal the only line printed. (Without the flag the refusal names
    both ways out at once: test_hardening's BAD_CONFIGS.)"""
    import warnings

    from conftest import run_main
    from procrl.train import cli

    monkeypatch.setattr(warnings, "formatwarning", warnings.formatwarning)  # cli sets it
    argv = ["debug=smoke", "plant.den=[1,-1.05]", "plant.allow_unstable=true"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, output = run_main(
            cli, [*argv, f"hydra.run.dir={tmp_path / 'run'}"], monkeypatch, capsys
        )
    assert code == 2
    shown = [warnings.formatwarning(w.message, w.category, w.filename, w.lineno) for w in caught]
    assert (
        "procrl.train: warning: training on an unstable plant (pole modulus 1.05); its state "
        "is clipped to ±1e+06 so outputs stay finite\n"
    ) in shown
    lines = output.strip().splitlines()
    assert (
        len(lines) == 1 and "needs a stable model" in lines[0] and "Use structure=none" in lines[0]
    )
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_a_run_trains_on_one_mismatch_filter_and_ships_another(tmp_path):
    """structure.training_mismatch_filter: the training env's filter alone; the
    evaluations that choose the shipped controller, and the controller, use
    structure.mismatch_filter."""
    from conftest import compose_config
    from procrl.config import Settings
    from procrl.rl.pipeline import setup

    cfg = compose_config(
        tmp_path,
        "debug=smoke",
        "logger=none",
        "structure=internal_model_full",
        "structure.mismatch_filter=2",
        "structure.training_mismatch_filter=0",
    )
    built = setup(cfg, Settings.from_config(cfg))
    trained = [t for t in built.collector.env.transform if hasattr(t, "filtered")]
    assert len(trained) == 1 and not trained[0].filtered
    shipped = built.evaluator.controller(
        built.actor, 0, {"validation": {"return": 0}, "test": {"return": 0}}
    )
    assert shipped.model.mismatch_filter == 2.0 == built.evaluator.model.mismatch_filter
    same = setup(
        compose_config(tmp_path, "debug=smoke", "logger=none", "structure.mismatch_filter=2"),
        Settings.from_config(cfg),
    )
    (filtered,) = [t for t in same.collector.env.transform if hasattr(t, "filtered")]
    assert filtered.filtered and filtered.smoothing == pytest.approx(mismatch_smoothing(2.0))


def test_a_run_trains_inside_one_trim_band_and_ships_another(tmp_path):
    """structure.training_trim_band: the training env's trim band alone (in the outputs'
    scale: the reactor's 0.02 is 0.0002 mol/L); the evaluations and the shipped
    controller use structure.trim_band."""
    from conftest import compose_config
    from procrl.config import Settings
    from procrl.rl.pipeline import setup

    overrides = ["experiment=cstr", "debug=smoke", "logger=none", "structure.trim_band=0.1"]
    cfg = compose_config(tmp_path, *overrides, "structure.training_trim_band=0.02")
    built = setup(cfg, Settings.from_config(cfg))
    (trained,) = [t for t in built.collector.env.transform if hasattr(t, "filtered")]
    torch.testing.assert_close(trained.trim_band, torch.tensor([0.0002]))
    shipped = built.evaluator.controller(
        built.actor, 0, {"validation": {"return": 0}, "test": {"return": 0}}
    )
    assert shipped.model.trim_band == 0.1 == built.evaluator.model.trim_band
