"""A controller of the column or the reactor, stepped one sample at a time with arrays,
gives the inputs the training env's transforms give it; its internal model steps as
the env's; and its file loads back."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import vector_controller as build
from conftest import vector_run
from procrl.rl.controller import Controller
from procrl.rl.evaluation import controller_policy

PAIRS = [
    ("woodberry", "none"),
    ("woodberry", "internal_model"),
    ("cstr", "none"),
    ("cstr", "internal_model"),
    ("cstr", "nonlinear"),
    ("cstr", "nonlinear_aux"),
]


@pytest.mark.parametrize(("name", "structure"), PAIRS)
def test_stepping_the_controller_gives_the_env_rollout(name, structure):
    plant, env, controller = build(name, structure)
    with torch.no_grad():
        rollout = env.rollout(80, controller_policy(controller), break_when_any_done=False)
    aux = "y_aux" in rollout
    for copy_index in range(2):
        controller.reset()
        for t in range(80):
            sample = rollout[copy_index, t]
            u = controller.step(
                y=sample["y"].numpy(),
                setpoint=sample["setpoint"].numpy(),
                y_aux=sample["y_aux"].numpy() if aux else None,
            )
            assert u.shape == (plant.n_u,)
            np.testing.assert_allclose(u, sample["action"].numpy(), rtol=0, atol=1e-4)


def test_a_vector_controller_file_loads_and_steps_alike(tmp_path):
    _, _, controller = build("cstr", "internal_model")
    controller.save(tmp_path / "controller.pt")
    loaded = Controller.load(tmp_path)
    for ctrl in (controller, loaded):
        ctrl.reset()
    for t in range(5):
        args = dict(y=[0.8773 + 0.001 * t], setpoint=[0.9], y_aux=[324.5])
        np.testing.assert_array_equal(controller.step(**args), loaded.step(**args))
    assert loaded.dims.u_start == (300.0,)


def test_a_vector_controller_names_what_it_reads():
    _, _, controller = build("cstr", "none")
    with pytest.raises(ValueError, match=r"reads 3 features a sample, 2 per tracked output"):
        controller.step(y=[0.88], setpoint=[0.9])


@pytest.mark.slow
@pytest.mark.parametrize(("name", "structure"), PAIRS)
def test_the_exported_controller_steps_as_the_torch_one(tmp_path, name, structure):
    from procrl.deploy.export import export
    from procrl_runtime import OnnxController

    plant, env, controller = vector_run(tmp_path, name, structure)
    path, worst = export(tmp_path)
    # float32 rounding: an ulp of the inputs' size (3e-5 at the reactor's 300 K)
    ulp = float(np.spacing(np.float32(np.max(np.abs([plant.u_min, plant.u_max])))))
    assert worst <= 2 * ulp
    onnx = OnnxController.load(path)
    assert onnx.vector  # the names of the run's plant config
    assert (
        onnx.signals
        == {
            "woodberry": {"y": ["xD", "xB"], "y_aux": [], "u": ["R", "S"]},
            "cstr": {"y": ["Ca"], "y_aux": ["T"], "u": ["Tc"]},
        }[name]
    )
    np.testing.assert_array_equal(onnx.u_min, plant.u_min)
    with torch.no_grad():
        rollout = env.rollout(80, controller_policy(controller), break_when_any_done=False)
    aux = "y_aux" in rollout
    for copy_index in range(2):
        onnx.reset()
        controller.reset()
        for t in range(80):
            sample = rollout[copy_index, t]
            args = dict(
                y=sample["y"].numpy(),
                setpoint=sample["setpoint"].numpy(),
                y_aux=sample["y_aux"].numpy() if aux else None,
            )
            u = onnx.step(**args)
            assert u.shape == (plant.n_u,)
            np.testing.assert_allclose(u, sample["action"].numpy(), rtol=0, atol=1e-4)
            np.testing.assert_allclose(u, controller.step(**args), rtol=0, atol=2 * ulp)
    pi = onnx.tuned_pi()
    assert pi.pairs == [(i, i) for i in range(plant.n_y)]
    np.testing.assert_array_equal(pi.u0, getattr(plant, "u0", None) or [0.0] * plant.n_u)


@pytest.mark.slow
def test_a_resumed_vector_controller_moves_from_the_input_the_plant_holds(tmp_path):
    """Bumpless take-over: with the window and inputs of a loop at rest at ``u``, the
    internal model at rest there too, the first step moves from ``u`` as a rest would."""
    from procrl.deploy.export import export
    from procrl_runtime import OnnxController

    vector_run(tmp_path, "woodberry", "internal_model")
    onnx = OnnxController.load(export(tmp_path)[0])
    u_held = np.array([0.3, -0.2])
    y_rest = (
        onnx.model.y_ref
        + onnx.model.c
        @ np.linalg.solve(np.eye(onnx.model.a.shape[0]) - onnx.model.a, onnx.model.b @ u_held)
        + onnx.model.d @ u_held
    )
    onnx.resume(y=y_rest, setpoint=y_rest, u=u_held)
    np.testing.assert_allclose(onnx.model.y_model, y_rest, atol=1e-12)
    np.testing.assert_allclose(onnx.state.u_history[0], np.tile(u_held, (2, 1)), atol=1e-7)
    first = onnx.state.window[0, 0].copy()
    assert np.all(onnx.state.window[0] == first)
    with pytest.raises(ValueError, match=r"needs 2 finite inputs"):
        onnx.resume(y=y_rest, setpoint=y_rest, u=[0.3])
    with pytest.raises(ValueError, match=r"reads 4 features a sample"):
        onnx.step(y=[0.1], setpoint=[0.2])
    with pytest.raises(ValueError, match=r"needs finite numbers"):
        onnx.step(y=[0.1, float("nan")], setpoint=[0.2, 0.0])


def test_a_vector_controller_is_exported_from_its_run(tmp_path):
    from procrl.deploy.export import ExportError, export

    _, _, controller = build("woodberry", "none")
    controller.save(tmp_path / "controller.pt")
    with pytest.raises(ExportError, match=r"controls 2 input\(s\) from 4 features .* config"):
        export(tmp_path)
    assert not (tmp_path / "controller.onnx").exists()
