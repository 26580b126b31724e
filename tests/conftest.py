"""Shared helpers for the tests: plants of the paper, a known-input rollout, configs,
and a smoke run trained and exported once per session."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import step_mdp

from procrl.plant.cstr import cstr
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


CSTR = dict(
    rhs=cstr,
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


@pytest.fixture
def paper_plant() -> PlantSpec:
    return PlantSpec(**PAPER)


def rollout_with_inputs(env: EnvBase, u: torch.Tensor) -> list[TensorDictBase]:
    """Step ``env`` with ``u[..., k, :]`` at step ``k``; return each step's tensordict."""
    td = env.reset()
    steps = []
    for k in range(u.shape[-2]):
        td["action"] = u[..., k, :]
        td = env.step(td)
        steps.append(td.clone())
        td = step_mdp(td)
    return steps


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


def train_and_export(run: Path, *overrides: str) -> Path:
    """``python -m procrl.train debug=smoke <overrides>`` into ``run``, then
    ``python -m procrl.export run=<run>``, both as a user runs them."""
    command = [sys.executable, "-m", "procrl.train", "debug=smoke", f"run_dir={run}"]
    result = subprocess.run(
        [*command, *overrides], capture_output=True, text=True, timeout=600, cwd=run
    )
    assert result.returncode == 0, result.stderr
    result = subprocess.run(
        [sys.executable, "-m", "procrl.export", f"run={run}"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"written: {run / 'controller.onnx'}")
    return run


@pytest.fixture(scope="session")
def smoke_pi_run(tmp_path_factory) -> Path:
    """The velocity actor from the tuned PI (so a smoke run already tracks as that PI
    does), the actor alone, with the end-of-run comparison (so the export carries the
    PI), trained and exported once for the session."""
    return train_and_export(
        tmp_path_factory.mktemp("smoke-pi"),
        "network.actor=velocity",
        "structure=none",
        "warm_start=pi",
        "train.baselines=true",
    )
