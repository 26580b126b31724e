"""Shared helpers for the tests: plants of the paper and a known-input rollout."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import step_mdp

from procrl.plant import PlantSpec

PAPER = dict(num=[0.05], den=[1, -0.86, 0, 0], dt=1.0, u_min=-10.0, u_max=30.0)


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


def compose_config(run_dir, *overrides: str, config_name: str = "config"):
    """The packaged training config composed with ``overrides``, writing into ``run_dir``."""
    from hydra import compose, initialize_config_dir

    from procrl.files import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name, overrides=[f"run_dir={run_dir}", *overrides])
