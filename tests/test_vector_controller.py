"""A controller of the column or the reactor, stepped one sample at a time with arrays,
gives the inputs the training env's transforms give it; its internal model steps as
the env's; and its file loads back."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from conftest import CSTR, WOOD_BERRY
from procrl.plant.build import window_normalisation
from procrl.plant.disturbances import Disturbances
from procrl.plant.env import make_env
from procrl.plant.mimo import TransferMatrix
from procrl.plant.ode import ODESpec
from procrl.plant.setpoints import PiecewiseConstantSetpoints, SetpointSequences
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl.rl.agents import dims_from_env
from procrl.rl.controller import Controller
from procrl.rl.evaluation import controller_policy
from procrl.rl.networks import NetworkSpec

PLANTS = {
    "woodberry": (
        lambda: TransferMatrix(**WOOD_BERRY),
        (-1.0, 1.0),
        [[[0.5, -0.5], [0.5, 0.3]], [[-0.4, 0.2], [0.6, 0.2]]],
    ),
    "cstr": (lambda: ODESpec(**CSTR), (0.85, 0.91), [[0.86, 0.9], [0.9, 0.88]]),
}


def build(name: str, structure: str, seed: int = 0):
    make_plant, (low, high), schedules = PLANTS[name]
    plant = make_plant()
    model = make_internal_model(plant, StructureSpec(kind=structure))
    env = make_env(
        plant,
        SetpointSequences(schedules, hold=40),
        num_envs=2,
        d_y=3,
        d_a=2,
        max_steps=80,
        disturbances=Disturbances(output_step=0.2 * (high - low), output_step_time=50),
        model=model,
        seed=seed,
    )
    scale, offset = window_normalisation(plant, PiecewiseConstantSetpoints(low, high))
    u_start = tuple(plant.u0) if hasattr(plant, "u0") else 0.0
    dims = dims_from_env(env, scale, offset, u_start=u_start)
    torch.manual_seed(seed)
    spec = NetworkSpec(hidden_size=16)
    controller = Controller(spec.make_actor(dims), spec, dims, model=copy.deepcopy(model))
    return plant, env, controller


@pytest.mark.parametrize("structure", ["none", "internal_model"])
@pytest.mark.parametrize("name", ["woodberry", "cstr"])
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


def test_the_onnx_export_names_what_it_takes(tmp_path):
    from procrl.deploy.export import ExportError, export

    _, _, controller = build("woodberry", "none")
    controller.save(tmp_path / "controller.pt")
    with pytest.raises(ExportError, match=r"controls 2 input\(s\) from 4 features .* SISO"):
        export(tmp_path)
    assert not (tmp_path / "controller.onnx").exists()
