"""procrl's plants as Gymnasium environments (``procrl.gym``): every registered one passes
Gymnasium's checker, and a fixed input sequence earns the rewards of procrl's TorchRL
env (and, for the paper plant, the same window)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

gymnasium = pytest.importorskip("gymnasium")  # the optional extra: pip install "procrl[gym]"

from gymnasium.utils.env_checker import check_env  # noqa: E402

import procrl.gym  # noqa: E402, F401  (registers the environments)
from procrl.cli import training_config  # noqa: E402
from procrl.gym import REGISTERED  # noqa: E402
from procrl.plant.build import make_plant, window_inputs  # noqa: E402
from procrl.plant.env import make_env  # noqa: E402
from procrl.plant.setpoints import FixedSetpoints  # noqa: E402

IDS = [f"procrl/{name}-v0" for name in REGISTERED]


@pytest.mark.parametrize("name", IDS)
def test_every_registered_environment_passes_gymnasiums_checker(name):
    with warnings.catch_warnings():  # its advice on unbounded and asymmetric boxes
        warnings.simplefilter("ignore", UserWarning)
        check_env(gymnasium.make(name).unwrapped)


@pytest.mark.parametrize("observation", ["raw", "internal_model"])
def test_the_other_observations_pass_the_checker(observation):
    env = gymnasium.make("procrl/Paper-v0", observation=observation)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        check_env(env.unwrapped)
    obs, _ = env.reset(seed=0, options={"setpoint": 3.0})
    assert obs.shape == ((2,) if observation == "raw" else (8,))


def test_a_plant_file_and_a_family_with_noise(tmp_path):
    from procrl.files import CONF_DIR

    (tmp_path / "site.yaml").write_text((CONF_DIR / "plant" / "fopdt.yaml").read_text())
    file = str(tmp_path / "site.yaml")
    env = gymnasium.make("procrl/Plant-v0", plant=file, randomize=True, noise_std=0.01)
    assert env.unwrapped.spec_plant.delay == 3  # the file's dead time
    first, _ = env.reset(seed=0)
    other, _ = env.reset(seed=1)
    assert first.shape == other.shape and not np.array_equal(first, other)
    with pytest.raises(ValueError, match="observation='pixels' must be one of"):
        gymnasium.make("procrl/Paper-v0", observation="pixels")


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "setpoint"), [("Paper", 3.0), ("Column", [0.5, -0.3]), ("Reactor", 0.89)]
)
def test_a_fixed_input_sequence_earns_the_torchrl_envs_rewards(name, setpoint):
    plant_name, overrides = REGISTERED[name]
    env = gymnasium.make(f"procrl/{name}-v0").unwrapped
    cfg = training_config(plant_name, overrides)
    plant = make_plant(cfg.plant)
    n_y, n_u = env.n_y, env.n_u
    low, high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    inputs = np.random.default_rng(0).uniform(low, high, size=(200, n_u))
    torchrl_env = make_env(
        plant,
        FixedSetpoints([setpoint]),
        d_y=int(cfg.state.d_y),
        d_a=window_inputs(cfg.state.d_a, plant, None),
        alpha=list(cfg.reward.alpha),
        max_steps=200,
    )
    state = torchrl_env.reset()
    obs, _ = env.reset(seed=0, options={"setpoint": setpoint})
    theirs, mine = [], []
    for t, u in enumerate(inputs):
        if name == "Paper":  # the same eq. 9 window, the past inputs after it
            expected = torch.cat([state["window"].reshape(-1), state["u_history"].reshape(-1)])
            np.testing.assert_allclose(obs, expected.numpy(), rtol=1e-5, atol=1e-5, err_msg=t)
        state.set("action", torch.tensor(u, dtype=torch.float32).reshape(1, n_u))
        step = torchrl_env.step(state)
        theirs.append(float(step["next", "reward"]))
        state = step["next"]
        obs, reward, terminated, truncated, _ = env.step(u.astype(np.float32))
        mine.append(reward)
        assert not terminated and truncated == (t == 199)
    assert n_y == len(np.atleast_1d(setpoint))
    # procrl's TorchRL env runs in float32 (its rewards agree with these float64 ones to a
    # few 1e-6); the reactor's tracking error is read in units of y_scale = 0.01 mol/L, so
    # its float32 RK4 shows a hundredfold there
    atol = 1e-4 if name == "Reactor" else 5e-6
    np.testing.assert_allclose(mine, theirs, rtol=0, atol=atol)
    print(f"{name}: max |r_gym - r_torchrl| = {np.max(np.abs(np.subtract(mine, theirs))):.2g}")
