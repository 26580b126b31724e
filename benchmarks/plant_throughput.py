"""Env steps per second of the paper plant, the Wood–Berry column and the CSTR, and of a
plain numpy RK4 loop of the CSTR over the same batch.

What it measures
    ``env.rollout(steps, policy, break_when_any_done=False)`` of the full transformed env
    of :func:`procrl.plant.env.make_env` (eq. 9 window with ``d_y = d_a = 2``, the eq. 13
    reward with ``alpha = (0.01, 0.005)`` in the plant's scales, 200-step episodes with
    automatic resets) for each plant of its ``conf/plant/*.yaml``, driven by a fixed
    input law (a proportional move around the start input). The numpy loop integrates
    the same CSTR right-hand side with the same RK4 (``substeps`` of the config) over
    ``[batch, 2]`` float32 arrays, clips the input and computes the same reward and
    window, with ``y``, ``u`` and the reward logged per step.

    One env step is one plant copy advancing one sample. Each figure is the median of 3
    timed repeats (``time.perf_counter``) after a warm-up.

    Targets: the CSTR env at least 10 % of the numpy loop; Wood–Berry at least the paper
    plant's rate.

How to run
    ``python benchmarks/plant_throughput.py`` (about 2 minutes on 2 CPU cores), or e.g.
    ``python benchmarks/plant_throughput.py --batch 4096 --steps 200 --threads 1``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from tensordict.nn import TensorDictModule

import procrl.schemas  # noqa: F401  (the typed config schemas)
from procrl.files import CONF_DIR
from procrl.plant.build import make_plant
from procrl.plant.env import make_env
from procrl.plant.setpoints import PiecewiseConstantSetpoints

ALPHA = (0.01, 0.005)
MAX_STEPS = 200
REPEATS = 3
WARMUP_STEPS = 20
# set-point range and the law's centre and gain per plant [y unit, u unit, u / y]
PLANTS = {
    "paper": dict(low=0, high=5, u_centre=0.0, gain=2.8),
    "woodberry": dict(low=-1, high=1, u_centre=0.0, gain=0.1),
    "cstr": dict(low=0.85, high=0.91, u_centre=300.0, gain=-50.0),
}


def plant_spec(name: str):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[f"plant={name}", "run_dir=."])
    return make_plant(cfg.plant)


def policy_for(name: str, n_u: int) -> TensorDictModule:
    law = PLANTS[name]

    def move(setpoint: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        error = (setpoint - y).sum(-1, keepdim=True)
        return (law["u_centre"] + law["gain"] * error).expand(*error.shape[:-1], n_u)

    return TensorDictModule(move, in_keys=["setpoint", "y"], out_keys=["action"])


def env_rate(name: str, batch: int, steps: int) -> float:
    spec = plant_spec(name)
    law = PLANTS[name]
    env = make_env(
        spec,
        PiecewiseConstantSetpoints(law["low"], law["high"]),
        num_envs=batch,
        alpha=ALPHA,
        max_steps=MAX_STEPS,
        seed=0,
    )
    policy = policy_for(name, env.action_spec.shape[-1])
    env.rollout(WARMUP_STEPS, policy, break_when_any_done=False)
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        env.rollout(steps, policy, break_when_any_done=False)
        times.append(time.perf_counter() - start)
    return batch * steps / statistics.median(times)


def cstr_numpy(x: np.ndarray, u: np.ndarray, p: dict) -> np.ndarray:
    """The CSTR's right-hand side in numpy (procrl.plant.cstr.cstr's equations)."""
    ca, temperature = x[:, 0:1], x[:, 1:2]
    rate = p["k0"] * np.exp(-p["activation_temperature"] / temperature) * ca
    flow = p["q"] / p["volume"]
    rho_c = p["rho"] * p["heat_capacity"]
    d_ca = flow * (p["feed_concentration"] - ca) - rate
    d_t = (
        flow * (p["feed_temperature"] - temperature)
        + (-p["reaction_heat"]) / rho_c * rate
        + p["ua"] / (rho_c * p["volume"]) * (u - temperature)
    )
    return np.concatenate([d_ca, d_t], axis=1)


def numpy_rate(batch: int, steps: int) -> float:
    spec = plant_spec("cstr")
    params = {k: np.float32(v) for k, v in spec.rhs.keywords.items()}
    law = PLANTS["cstr"]
    h = np.float32(spec.sample_time / spec.substeps)
    rng = np.random.default_rng(0)
    alpha = np.asarray(ALPHA, dtype=np.float32)
    scale_y, scale_u = np.float32(spec.y_scale[0]), np.float32(spec.u_scale[0])

    def run(count: int) -> None:
        x = np.tile(np.asarray(spec.x_start, dtype=np.float32), (batch, 1))
        setpoint = rng.uniform(law["low"], law["high"], (batch, 1)).astype(np.float32)
        u_cost = np.full((batch, 3), np.float32(spec.u0[0]))
        window = np.zeros((batch, 3, 3), dtype=np.float32)
        logs = [np.empty((count, batch), np.float32) for _ in range(3)]
        for k in range(count):
            y = x[:, 0:1]
            u = np.clip(law["u_centre"] + law["gain"] * (setpoint - y), 295.0, 302.0)
            u = u.astype(np.float32)
            for _ in range(spec.substeps):
                k1 = cstr_numpy(x, u, params)
                k2 = cstr_numpy(x + 0.5 * h * k1, u, params)
                k3 = cstr_numpy(x + 0.5 * h * k2, u, params)
                k4 = cstr_numpy(x + h * k3, u, params)
                x = x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
            u_cost[:, 1:] = u_cost[:, :-1]
            u_cost[:, 0] = u[:, 0]
            moves = (u_cost[:, :-1] - u_cost[:, 1:]) / scale_u
            reward = -(np.abs(setpoint - x[:, 0:1]) / scale_y)[:, 0] - np.sqrt(
                np.square(moves) @ alpha
            )
            window[:, :-1] = window[:, 1:]
            window[:, -1] = np.concatenate([x[:, 0:1], setpoint - x[:, 0:1], x[:, 1:2]], 1)
            logs[0][k], logs[1][k], logs[2][k] = x[:, 0], u[:, 0], reward

    run(WARMUP_STEPS)
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        run(steps)
        times.append(time.perf_counter() - start)
    return batch * steps / statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=4096)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rates = {name: env_rate(name, args.batch, args.steps) for name in PLANTS}
    rates["cstr numpy RK4"] = numpy_rate(args.batch, args.steps)
    print(
        f"\nenv steps per second, batch {args.batch}, {args.steps} steps, "
        f"torch threads {args.threads}, median of {REPEATS}"
    )
    for name, rate in rates.items():
        print(f"  {name:<16} {rate:>12.4g}")
    cstr_ratio = rates["cstr"] / rates["cstr numpy RK4"]
    print(f"  cstr env / numpy RK4      {cstr_ratio:.1%}  (target >= 10 %)")
    wb_ratio = rates["woodberry"] / rates["paper"]
    print(f"  woodberry / paper         {wb_ratio:.1%}  (target >= 100 %)")


if __name__ == "__main__":
    main()
