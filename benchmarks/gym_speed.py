"""Time of a Gymnasium step of procrl's plants (``procrl.gym``), one core.

What it measures
    ``--steps`` steps (10 000) of each registered environment with a fixed random input
    sequence, resets at the episodes' ends included, after 200 steps of warm-up; and, for
    the paper plant, the same steps of procrl's TorchRL env of one copy
    (``procrl.plant.env.make_env``), which the Gymnasium environment does not wrap.

How to run
    ``python benchmarks/gym_speed.py [--steps 10000]`` (about 20 s).
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium
import numpy as np
import torch

import procrl.gym  # noqa: F401
from procrl.gym import REGISTERED
from procrl.plant.env import make_env
from procrl.plant.setpoints import PiecewiseConstantSetpoints
from procrl.plant.spec import PlantSpec


def gym_seconds(name: str, steps: int) -> float:
    env = gymnasium.make(f"procrl/{name}-v0").unwrapped
    low, high = env.action_space.low, env.action_space.high
    inputs = np.random.default_rng(0).uniform(low, high, (steps + 200, env.n_u)).astype(np.float32)
    env.reset(seed=0)
    start = 0.0
    for k, u in enumerate(inputs):
        if k == 200:
            start = time.perf_counter()
        _, _, _, truncated, _ = env.step(u)
        if truncated:
            env.reset()
    return time.perf_counter() - start


def torchrl_seconds(steps: int) -> float:
    plant = PlantSpec(num=[0.05], den=[1, -0.86, 0, 0], dt=1.0, u_min=-10.0, u_max=30.0)
    env = make_env(plant, PiecewiseConstantSetpoints(0.0, 5.0, integer=True), seed=0)
    state = env.reset()
    inputs = torch.rand(steps, 1) * 40 - 10
    start = time.perf_counter()
    for u in inputs:
        state.set("action", u.reshape(1, 1))
        state = env.step(state)["next"]
        if state["done"].any():
            state = env.reset()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    for name in REGISTERED:
        seconds = gym_seconds(name, args.steps)
        print(f"procrl/{name}-v0: {args.steps} steps in {seconds:.2f} s "
              f"({seconds / args.steps * 1e6:.0f} us a step)")  # fmt: skip
    steps = args.steps // 5
    seconds = torchrl_seconds(steps)
    print(f"TorchRL env of the paper plant, one copy: {seconds / steps * 1e6:.0f} us a step")


if __name__ == "__main__":
    main()
