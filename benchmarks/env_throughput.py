"""Env steps per second of the full transformed env against a plain numpy loop.

What it measures
    The env of :func:`procrl.plant.env.make_env` (plant ``y_t = 0.86 y_{t-1} + 0.05 u_{t-3}``,
    eq. 9 window with ``d_y = d_a = 2``, eq. 13 reward with ``alpha = (0.01, 0.005)``,
    200-step episodes with automatic resets) driven by a fixed input law
    ``u = K_ff sp + K_p (sp - y)``, at several batch sizes, three ways:

    * ``rollout``: ``env.rollout(steps, policy, break_when_any_done=False)``;
    * ``collector``: one batch of ``batch * steps`` frames from a
      ``torchrl.collectors.Collector``;
    * ``numpy``: the same difference equation and bookkeeping written as a plain numpy
      loop over ``[batch, ...]`` arrays: state-space step, ``(y, sp - y)`` window of 3,
      input history of 2, reward ``-(|sp - y| + sqrt(0.01 du1^2 + 0.005 du2^2))``,
      episode return, time limit and resets, with ``y``, ``u`` and the reward logged
      per step.

    One env step is one plant copy advancing one sample: a batch-64 step counts 64.
    Each figure is the median of 3 timed repeats (``time.perf_counter``) after a warm-up.

How to run
    ``python benchmarks/env_throughput.py`` (about 2 minutes on 2 CPU cores), or e.g.
    ``python benchmarks/env_throughput.py --batches 1 64 --steps 500 --threads 2``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector

from procrl.plant.env import make_env
from procrl.plant.lti import PlantSpec
from procrl.plant.setpoints import PiecewiseConstantSetpoints

PLANT = PlantSpec(num=[0.05], den=[1, -0.86, 0, 0], dt=1.0, u_min=-10.0, u_max=30.0)
SETPOINT_LOW, SETPOINT_HIGH = 0, 5  # integer set-points, as in the paper [y unit]
D_Y, D_A = 2, 2
ALPHA = (0.01, 0.005)  # Q diagonal, weight of u_t - u_{t-1} first
MAX_STEPS = 200  # episode length T [samples]
FEEDFORWARD_GAIN = 2.8  # about 1 / steady-state gain (0.357) [u unit / y unit]
PROPORTIONAL_GAIN = 1.0  # [u unit / y unit]
REPEATS = 3
WARMUP_STEPS = 50


def input_law(setpoint, y):
    """The fixed policy ``u = K_ff sp + K_p (sp - y)``, for torch tensors and numpy arrays."""
    return FEEDFORWARD_GAIN * setpoint + PROPORTIONAL_GAIN * (setpoint - y)


def make_policy() -> TensorDictModule:
    return TensorDictModule(input_law, in_keys=["setpoint", "y"], out_keys=["action"])


def build_env(num_envs: int):
    setpoints = PiecewiseConstantSetpoints(SETPOINT_LOW, SETPOINT_HIGH, integer=True)
    return make_env(
        PLANT,
        setpoints,
        num_envs=num_envs,
        d_y=D_Y,
        d_a=D_A,
        alpha=ALPHA,
        max_steps=MAX_STEPS,
        seed=0,
    )


def elapsed(run: Callable[[], object]) -> float:
    """Wall time of one call of ``run`` [s]."""
    start = time.perf_counter()
    run()
    return time.perf_counter() - start


def rollout_times(num_envs: int, steps: int) -> list[float]:
    env = build_env(num_envs)
    policy = make_policy()
    env.rollout(WARMUP_STEPS, policy, break_when_any_done=False)
    return [
        elapsed(lambda: env.rollout(steps, policy, break_when_any_done=False))
        for _ in range(REPEATS)
    ]


def collector_times(num_envs: int, steps: int) -> list[float]:
    frames = num_envs * steps
    collector = Collector(
        build_env(num_envs),
        make_policy(),
        frames_per_batch=frames,
        total_frames=frames * (REPEATS + 1),
        auto_register_policy_transforms=False,
    )
    batches = iter(collector)
    next(batches)  # warm-up: first reset, buffer allocation
    times = [elapsed(lambda: next(batches)) for _ in range(REPEATS)]
    collector.shutdown()
    return times


def shift_in(window: np.ndarray, newest: np.ndarray) -> None:
    """Drop the oldest sample of ``window`` [N, L, k] and append ``newest`` [N, k], in place."""
    window[:, :-1] = window[:, 1:]
    window[:, -1] = newest


class NumpyTracking:
    """``num_envs`` copies of the env's step in float32 numpy: plant, state, reward, resets."""

    def __init__(self, num_envs: int, seed: int = 0) -> None:
        a, b, c, d = (m.astype(np.float32) for m in PLANT.state_space())
        self.a_t, self.b_t, self.c_t, self.d_t = a.T.copy(), b.T.copy(), c.T.copy(), d.T.copy()
        self.alpha = np.asarray(ALPHA, dtype=np.float32).reshape(-1, 1)
        self.rng = np.random.default_rng(seed)
        n_x = a.shape[0]
        self.schedule = np.zeros((num_envs, MAX_STEPS + 1), dtype=np.float32)
        self.x = np.zeros((num_envs, n_x), dtype=np.float32)
        self.y = np.zeros((num_envs, 1), dtype=np.float32)
        self.setpoint = np.zeros((num_envs, 1), dtype=np.float32)
        self.t = np.zeros((num_envs, 1), dtype=np.int64)
        self.step_count = np.zeros((num_envs, 1), dtype=np.int64)
        self.episode_reward = np.zeros((num_envs, 1), dtype=np.float32)
        self.window = np.zeros((num_envs, D_Y + 1, 2), dtype=np.float32)  # (y, sp - y)
        self.u_history = np.zeros((num_envs, D_A, 1), dtype=np.float32)
        self.u_cost = np.zeros((num_envs, len(ALPHA) + 1, 1), dtype=np.float32)
        self.reset(np.ones(num_envs, dtype=bool))

    def reset(self, copies: np.ndarray) -> None:
        """Put the chosen copies at rest with a new constant set-point."""
        count = int(copies.sum())
        setpoint = self.rng.integers(SETPOINT_LOW, SETPOINT_HIGH + 1, (count, 1))
        self.schedule[copies] = np.repeat(setpoint, MAX_STEPS + 1, axis=1)
        for state in (self.x, self.y, self.t, self.step_count, self.episode_reward):
            state[copies] = 0
        self.u_history[copies] = 0.0
        self.u_cost[copies] = 0.0
        self.setpoint[copies] = self.schedule[copies, :1]
        ye = np.concatenate([self.y[copies], self.setpoint[copies] - self.y[copies]], axis=-1)
        self.window[copies] = ye[:, None, :]

    def step(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply ``u`` [N, 1]; return the applied input and the reward, both [N, 1]."""
        u = np.clip(u, PLANT.u_min, PLANT.u_max)
        self.x = self.x @ self.a_t + u @ self.b_t
        y = self.x @ self.c_t + u @ self.d_t
        tracking_error = np.abs(self.setpoint - y)
        self.t += 1
        self.setpoint = np.take_along_axis(self.schedule, np.minimum(self.t, MAX_STEPS), axis=1)
        self.y = y
        shift_in(self.window, np.concatenate([y, self.setpoint - y], axis=-1))
        shift_in(self.u_history, u)
        shift_in(self.u_cost, u)
        increments = np.diff(self.u_cost[:, :, 0], axis=1)[:, ::-1]  # most recent first
        reward = -(tracking_error + np.sqrt(np.square(increments) @ self.alpha))
        self.episode_reward += reward
        self.step_count += 1
        truncated = self.step_count[:, 0] >= MAX_STEPS
        if truncated.any():
            self.reset(truncated)
        return u, reward


def numpy_run(loop: NumpyTracking, steps: int) -> None:
    """One rollout from rest, logging ``y``, ``u`` and the reward of every step."""
    num_envs = loop.x.shape[0]
    loop.reset(np.ones(num_envs, dtype=bool))
    y_log, u_log, reward_log = (np.empty((steps, num_envs, 1), np.float32) for _ in range(3))
    for k in range(steps):
        u, reward = loop.step(input_law(loop.setpoint, loop.y))
        y_log[k], u_log[k], reward_log[k] = loop.y, u, reward


def numpy_times(num_envs: int, steps: int) -> list[float]:
    loop = NumpyTracking(num_envs)
    numpy_run(loop, WARMUP_STEPS)
    return [elapsed(lambda: numpy_run(loop, steps)) for _ in range(REPEATS)]


def default_steps(num_envs: int) -> int:
    """Steps per measurement: 1000 for small batches, fewer for large ones (~1 s each)."""
    return min(1000, max(200, 2**20 // num_envs))


def measure(num_envs: int, steps: int) -> dict[str, float]:
    """Env steps per second of each method at one batch size (median of the repeats)."""
    methods = {"rollout": rollout_times, "collector": collector_times, "numpy": numpy_times}
    return {
        name: num_envs * steps / statistics.median(times(num_envs, steps))
        for name, times in methods.items()
    }


def print_table(rows: list[tuple[int, int, dict[str, float]]]) -> None:
    header = (
        f"{'batch':>6} {'steps':>6} {'rollout/s':>12} {'collector/s':>12} {'numpy/s':>12} "
        f"{'rollout/np':>11} {'collector/np':>13}"
    )
    print(header)
    print("-" * len(header))
    for num_envs, steps, rate in rows:
        print(
            f"{num_envs:>6} {steps:>6} {rate['rollout']:>12.4g} {rate['collector']:>12.4g} "
            f"{rate['numpy']:>12.4g} {rate['rollout'] / rate['numpy']:>11.2%} "
            f"{rate['collector'] / rate['numpy']:>13.2%}"
        )


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="steps per measurement (default: 1000, down to 256 at batch 4096)",
    )
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64, 4096])
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    rows = []
    for num_envs in args.batches:
        steps = args.steps or default_steps(num_envs)
        print(f"batch {num_envs}: {steps} steps x {REPEATS} repeats ...", flush=True)
        rows.append((num_envs, steps, measure(num_envs, steps)))
    print(f"\nenv steps per second (torch threads: {args.threads}, median of {REPEATS})")
    print_table(rows)


if __name__ == "__main__":
    main()
