"""Shared helpers for the tests: plants of the paper, a known-input rollout, configs,
and a smoke run trained and exported once per session."""

from __future__ import annotations

import copy
import json
import os
import shutil
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from filelock import FileLock

# torch, TorchRL and procrl's plants load where a test needs them, not here: under
# pytest-xdist the controlling process imports this file too, and runs no test
if TYPE_CHECKING:
    from tensordict import TensorDictBase
    from torchrl.envs import EnvBase

    from procrl.plant.lti import PlantSpec

PAPER = dict(num=[0.05], den=[1, -0.86, 0, 0], dt=1.0, u_min=-10.0, u_max=30.0)
# conf/plant/woodberry.yaml and conf/plant/cstr.yaml, as keyword arguments
WOOD_BERRY = dict(
    num=[[[12.8], [-18.9]], [[6.6], [-19.4]]],
    den=[[[16.7, 1.0], [21.0, 1.0]], [[10.9, 1.0], [14.4, 1.0]]],
    delay=[[1, 3], [7, 3]],
    dt=None,
    sample_time=1.0,
    u_min=[-1.0, -1.0],
    u_max=[1.0, 1.0],
)


def __getattr__(name: str):
    """``CSTR``, built on first use (its right-hand side is procrl's, which imports torch)."""
    if name == "CSTR":
        from procrl.plant.cstr import cstr

        return {"rhs": cstr, **CSTR_FIELDS}
    raise AttributeError(name)


CSTR_FIELDS = dict(  # conf/plant/cstr.yaml as keyword arguments, but the right-hand side
    states=["Ca", "T"],
    x0=[0.88, 324.5],
    u0=[300.0],
    inputs=["Tc"],
    u_min=[295.0],
    u_max=[302.0],
    measured=["Ca", "T"],
    tracked=["Ca"],
    sample_time=0.1,
    substeps=4,
    y_scale=[0.01],
    u_scale=[7.0],
)


def pytest_configure(config) -> None:
    """In a worker of ``pytest -n 2``: one torch thread, here and in the commands the
    tests start, so that two workers share two cores without each one's intra-op
    threads contending for the other's core."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        import torch

        os.environ["OMP_NUM_THREADS"] = "1"
        torch.set_num_threads(1)


@pytest.fixture
def paper_plant() -> PlantSpec:
    from procrl.plant.lti import PlantSpec

    return PlantSpec(**PAPER)


def rollout_with_inputs(env: EnvBase, u) -> list[TensorDictBase]:
    """Step ``env`` with ``u[..., k, :]`` at step ``k`` (a tensor); return each step's
    tensordict."""
    from torchrl.envs.utils import step_mdp

    td = env.reset()
    steps = []
    for k in range(u.shape[-2]):
        td["action"] = u[..., k, :]
        td = env.step(td)
        steps.append(td.clone())
        td = step_mdp(td)
    return steps


def run_main(entry, argv: list[str], monkeypatch, capsys, *, cwd=None) -> tuple[int, str]:
    """A command's entry point (``procrl.train.cli``, …) run in this process with
    ``argv`` (in ``cwd``), as the shell would start it: its exit status (0 when it
    returns) and what it printed."""
    code, out, err = run_apart(entry, argv, monkeypatch, capsys, cwd=cwd)
    return code, out + err


def run_apart(entry, argv: list[str], monkeypatch, capsys, *, cwd=None) -> tuple[int, str, str]:
    """:func:`run_main` with what the command printed on stdout and on stderr apart."""
    monkeypatch.setattr(sys, "argv", ["procrl", *argv])
    if cwd is not None:
        monkeypatch.chdir(cwd)
    try:
        entry()
        code = 0
    except SystemExit as stopped:
        code = stopped.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def compose_config(run_dir, *overrides: str, config_name: str = "config", hydra: bool = False):
    """The packaged training config composed with ``overrides``, writing into ``run_dir``
    (with hydra's own section, the sweeper's parameters among them, when ``hydra``)."""
    from hydra import compose, initialize_config_dir

    import procrl.schemas  # noqa: F401  (stores the typed schemas the YAML options extend)
    from procrl.files import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(
            config_name, overrides=[f"run_dir={run_dir}", *overrides], return_hydra_config=hydra
        )


def built_once(tmp_path_factory, name: str, build) -> Path:
    """The folder ``build(folder)`` fills, built once per test run by whichever pytest-xdist
    worker asks first while the others wait for it (a file lock), then shared by all.
    Tests read it; a test that writes into a run works on a copy (:func:`copy_of`)."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # this run's folder, above each worker's own
    folder = base / f"shared-{name}"
    with FileLock(f"{folder}.lock"):
        if not (folder / BUILT).is_file():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            build(folder)
            (folder / BUILT).touch()
    return folder


BUILT = ".built"  # written last: the folder is complete


def copy_of(run: Path, directory: Path) -> Path:
    """A copy of a shared run in ``directory`` (``directory/run``), for a test that writes
    into it (an evaluation, a deleted file)."""
    target = directory / "run"
    shutil.copytree(run, target, ignore=shutil.ignore_patterns(BUILT))
    return target


@pytest.fixture(scope="session")
def smoke_pi_run(tmp_path_factory) -> Path:
    """The velocity actor from the tuned PI (so a smoke run already tracks as that PI
    does and its metrics.json records the PI, which the export carries), the actor
    alone, trained and exported once per test run."""
    overrides = ("network.actor=velocity", "structure=none", "warm_start=pi")
    return built_once(
        tmp_path_factory, "smoke-pi", lambda run: train_and_export_here(run, *overrides)
    )


def train_and_export_here(run: Path, *overrides: str) -> Path:
    """What ``python -m procrl.train debug=smoke run_dir=<run> <overrides>`` then ``python
    -m procrl.export run=<run>`` write, in this process (no interpreter to start; the
    commands themselves: test_train's test_cli_trains_with_overrides_…, test_export's
    test_the_command_exports_a_trained_run)."""
    from procrl.deploy.export import export
    from procrl.reports.comparison import judge_run
    from procrl.rl.train import train

    train(compose_config(run, "debug=smoke", "train.progress=false", *overrides), judge=judge_run)
    export(run)
    return run


@pytest.fixture(scope="session")
def paper_run(tmp_path_factory) -> Path:
    """A smoke run of the default (the paper's actor inside the internal model), exported,
    once per test run: for the tests that need *a* trained run of the paper plant
    (evaluate, export, the robustness report)."""
    return built_once(tmp_path_factory, "paper", train_and_export_here)


def _column():
    from procrl.plant.mimo import TransferMatrix

    return TransferMatrix(**WOOD_BERRY)


def _reactor():
    from procrl.plant.cstr import cstr
    from procrl.plant.ode import ODESpec

    return ODESpec(**CSTR_FIELDS, rhs=cstr)


VECTOR_PLANTS = {
    "woodberry": (_column, (-1.0, 1.0), [[[0.5, -0.5], [0.5, 0.3]], [[-0.4, 0.2], [0.6, 0.2]]]),
    "cstr": (_reactor, (0.85, 0.91), [[0.86, 0.9], [0.9, 0.88]]),
}


def vector_controller(name: str, structure: str, seed: int = 0):
    """A small untrained controller of the column or the reactor (structure ``none``,
    ``internal_model``, or for the reactor ``nonlinear``: the internal model its own
    right-hand side, ``nonlinear_aux``: and the window's T the model's), its plant, and
    a 2-copy env of 80 samples it steps in."""
    import torch

    from procrl.plant.build import window_normalisation
    from procrl.plant.disturbances import Disturbances
    from procrl.plant.env import make_env
    from procrl.plant.setpoints import PiecewiseConstantSetpoints, SetpointSequences
    from procrl.plant.structure import StructureSpec, make_internal_model
    from procrl.rl.agents import dims_from_env
    from procrl.rl.controller import Controller
    from procrl.rl.networks import NetworkSpec

    make_plant, (low, high), schedules = VECTOR_PLANTS[name]
    plant = make_plant()
    if structure.startswith("nonlinear"):  # the ODE plant's right-hand side as its model
        aux = structure == "nonlinear_aux"  # ... and the window's T the model's
        model = make_internal_model(plant, StructureSpec(model="nonlinear", model_aux=aux))
    else:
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


def vector_run(tmp_path, name: str, structure: str):
    """A run directory as training leaves it for a small untrained controller of the
    column or the reactor: the controller, the config, the PI; its plant, env and
    controller."""
    from omegaconf import OmegaConf

    plant, env, controller = vector_controller(name, structure)
    controller.save(tmp_path / "controller.pt")
    OmegaConf.save(compose_config(tmp_path, f"experiment={name}"), tmp_path / "config.yaml")
    pi = {"pairs": [[i, i] for i in range(plant.n_y)], "kp": [0.5] * plant.n_y}
    pi["ki"] = [0.05] * plant.n_y
    (tmp_path / "metrics.json").write_text(json.dumps({"pi": pi}))
    return plant, env, controller
