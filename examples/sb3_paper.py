"""A policy trained by Stable-Baselines3 on procrl's paper plant, judged by procrl.

    pip install "procrl[gym]" stable-baselines3
    python examples/sb3_paper.py --steps 40000 --out outputs/sb3   # trains, saves policy.zip
    PROCRL_SB3_POLICY=outputs/sb3/policy.zip \
        python -m procrl.evaluate controller=examples/sb3_paper.py:Policy
    python -m procrl.report --rank outputs/evaluate <a run>/evaluation

Training uses the Gymnasium environment ``procrl/Paper-v0`` (``import procrl.gym``): the
paper's window as the observation, its reward, its integer set-points. :class:`Policy`
is the trained network in procrl's controller interface (``reset()``,
``step(y=…, setpoint=…)``): the same observation rebuilt from each measured sample
(:class:`procrl.gym.Observation`), the network's deterministic action as the input.
Stable-Baselines3 is this example's dependency, not procrl's.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import gymnasium
import numpy as np
from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise

import procrl.gym  # noqa: F401  (registers procrl/Paper-v0)
from procrl.gym import Observation

ENV = "procrl/Paper-v0"
POLICY_ENV = "PROCRL_SB3_POLICY"  # the saved policy Policy loads (default: outputs/sb3)
DEFAULT_POLICY = Path("outputs/sb3/policy.zip")


def train(steps: int, out: Path, seed: int = 0) -> Path:
    """TD3 (Stable-Baselines3's defaults, Gaussian exploration of a tenth of the input
    range) for ``steps`` samples; the policy saved as ``out/policy.zip``."""
    env = gymnasium.make(ENV)
    span = env.action_space.high - env.action_space.low
    noise = NormalActionNoise(mean=np.zeros(1), sigma=0.1 * span)
    model = TD3(
        "MlpPolicy",
        env,
        action_noise=noise,
        learning_starts=min(1000, steps // 2),
        seed=seed,
        verbose=0,
        device="cpu",
    )
    model.learn(total_timesteps=steps)
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "policy")
    return out / "policy.zip"


class Policy:
    """The saved TD3 policy as a procrl controller: one per episode, built without
    arguments (``procrl.evaluate controller=examples/sb3_paper.py:Policy``)."""

    def __init__(self) -> None:
        path = Path(os.environ.get(POLICY_ENV, DEFAULT_POLICY))
        self.model = TD3.load(path, device="cpu")
        self.observation = Observation(gymnasium.make(ENV).unwrapped)

    def reset(self) -> None:
        self.observation.reset()

    def step(self, *, y: float, setpoint: float) -> float:
        obs = self.observation.observe(y=y, setpoint=setpoint)
        action, _ = self.model.predict(obs, deterministic=True)
        u = float(
            np.clip(action[0], self.model.action_space.low[0], self.model.action_space.high[0])
        )
        self.observation.applied(u)
        return u


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40_000, help="training samples")
    parser.add_argument("--out", type=Path, default=DEFAULT_POLICY.parent)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    path = train(args.steps, args.out, args.seed)
    print(f"written: {path}")
    print(
        f"judge it: {POLICY_ENV}={path} python -m procrl.evaluate "
        "controller=examples/sb3_paper.py:Policy"
    )


if __name__ == "__main__":
    main()
