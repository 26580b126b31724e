"""The PI reference of a plant with several loops or a nonlinear one: one velocity-form
PI per paired output and input (decentralised control), all gains tuned jointly on the
RL reward through the very env the RL controller is scored in.

The SISO transfer function keeps :func:`procrl.baselines.pi.tune_pi` (its fast closed
form simulation); this one steps the env itself (batched over candidate gains), so it
fits any plant procrl simulates, a matrix or an ODE, with the reward's scales.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase

from procrl.files import METRICS_FILE
from procrl.plant.env import make_eval_env
from procrl.plant.metrics import episode_metrics
from procrl.plant.protocol import EVAL_ALPHA, EVAL_STEPS
from procrl_runtime import DecentralisedPI

# The tuning's cross-entropy search: candidates per generation (one batched rollout
# each), the best kept to shape the next, and generations.
_POPULATION, _ELITE, _GENERATIONS = 96, 12, 14


class _BatchedPI:
    """The PI of many gain candidates at once, as the policy of an env rollout: copy
    ``c`` of the batch runs the candidate ``c // episodes``."""

    def __init__(self, pairs, kp: torch.Tensor, ki: torch.Tensor, n_u: int) -> None:
        self.outputs = [i for i, _ in pairs]
        self.inputs = [j for _, j in pairs]
        self.kp, self.ki, self.n_u = kp, ki, n_u
        self.error_last = None

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        error = td["setpoint"][..., self.outputs] - td["y"][..., self.outputs]
        start = td["t"] == 0
        if self.error_last is None:
            self.error_last = torch.zeros_like(error)
        self.error_last = torch.where(start, torch.zeros_like(error), self.error_last)
        u = td["u_last"].clone()
        u[..., self.inputs] = (
            u[..., self.inputs] + self.kp * (error - self.error_last) + self.ki * error
        )
        self.error_last = error
        td["action"] = u
        return td


def default_pairs(plant: object) -> list[tuple[int, int]]:
    """Output ``i`` with input ``i`` (xD–R and xB–S on Wood–Berry; Ca–Tc on the CSTR)."""
    return [(i, i) for i in range(min(plant.n_y, plant.n_u))]


def loop_gains(plant: object, pairs: Sequence[tuple[int, int]]) -> np.ndarray:
    """The static gain of each paired channel: from the matrix, or for an ODE plant
    from its linearisation at the start (the steady state of ``u0``)."""
    if hasattr(plant, "linearised"):
        linear = plant.linearised()
        a, b, c = (np.asarray(m) for m in (linear.A, linear.B, linear.C))
        gain = c @ np.linalg.solve(np.eye(a.shape[0]) - a, b)
    else:
        gain = np.asarray(plant.steady_state_gain, dtype=float)
    return np.array([gain[i, j] for i, j in pairs])


def pi_returns(
    plant: object,
    pairs: Sequence[tuple[int, int]],
    kp: np.ndarray,
    ki: np.ndarray,
    setpoints: Sequence[object],
    *,
    alpha: Sequence[float] = EVAL_ALPHA,
    steps: int = EVAL_STEPS,
) -> np.ndarray:
    """Mean episode return ``[G]`` over ``setpoints`` of ``G`` gain candidates
    (``kp``, ``ki``: ``[G, loops]``), all stepped through one env of ``G × S`` copies."""
    kp_t = torch.as_tensor(np.atleast_2d(kp), dtype=torch.float32)
    ki_t = torch.as_tensor(np.atleast_2d(ki), dtype=torch.float32)
    candidates, episodes = kp_t.shape[0], len(setpoints)
    env = make_eval_env(
        plant, list(setpoints) * candidates, d_y=0, d_a=0, alpha=alpha, max_steps=steps
    )
    policy = _BatchedPI(
        pairs,
        kp_t.repeat_interleave(episodes, dim=0),
        ki_t.repeat_interleave(episodes, dim=0),
        plant.n_u,
    )
    with torch.no_grad():
        rollout = env.rollout(steps, policy, break_when_any_done=False)
    returns = episode_metrics(rollout)["return"].double().numpy()
    return returns.reshape(candidates, episodes).mean(-1)


def tune_decentralised_pi(
    plant: object,
    setpoints: Sequence[object],
    *,
    pairs: Sequence[tuple[int, int]] | None = None,
    alpha: Sequence[float] = EVAL_ALPHA,
    steps: int = EVAL_STEPS,
    seed: int = 0,
) -> DecentralisedPI:
    """All loops' gains jointly maximising the mean return on ``setpoints`` (episodes
    from the start), by a cross-entropy search on the log-gains: log-uniform candidates
    around ``1 / |K|`` of each loop's static gain ``K``, then generations drawn around the
    best ``_ELITE`` of the last, the best candidate so far always kept. A generation is
    one rollout of the env over all its candidates, so the search costs ``_GENERATIONS``
    rollouts whatever the number of gains (a Nelder-Mead search steps one rollout per
    point: some 700 of them for Wood–Berry's four gains)."""
    pairs = default_pairs(plant) if pairs is None else [tuple(p) for p in pairs]
    gains = loop_gains(plant, pairs)
    if np.any(gains == 0) or not np.all(np.isfinite(gains)):
        raise ValueError(f"a paired channel has no static gain ({gains.tolist()}): pair others")
    signs, unit = np.sign(gains), 1.0 / np.abs(gains)
    loops = len(pairs)

    def unpack(log_gains: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        log_gains = np.atleast_2d(log_gains)
        kp = signs * unit * np.exp(log_gains[:, :loops])
        ki = signs * unit * np.exp(log_gains[:, loops:])
        return kp, ki

    def cost(log_gains: np.ndarray) -> np.ndarray:
        kp, ki = unpack(log_gains)
        return -pi_returns(plant, pairs, kp, ki, setpoints, alpha=alpha, steps=steps)

    rng = np.random.default_rng(seed)
    # log-gains: kp in [0.01, 10] / |K|, ki in [0.001, 1] / |K| per sample, to start
    low = np.r_[np.full(loops, np.log(0.01)), np.full(loops, np.log(0.001))]
    high = np.r_[np.full(loops, np.log(10.0)), np.full(loops, np.log(1.0))]
    population = low + (high - low) * rng.random((_POPULATION, 2 * loops))
    best, best_cost = population[0], np.inf
    for _ in range(_GENERATIONS):
        scores = cost(population)
        order = np.argsort(scores)
        if scores[order[0]] < best_cost:
            best, best_cost = population[order[0]], scores[order[0]]
        elite = population[order[:_ELITE]]
        mean, std = elite.mean(0), np.maximum(elite.std(0), 0.01)
        drawn = mean + std * rng.standard_normal((_POPULATION - 1, 2 * loops))
        population = np.vstack([best[None], drawn])
    kp, ki = unpack(best)
    u0 = getattr(plant, "u0", None) or [0.0] * plant.n_u
    return DecentralisedPI(pairs, kp[0], ki[0], plant.u_min, plant.u_max, u0)


def pi_record(pi: object) -> dict:
    """The gains of a PI reference as ``metrics.json`` records them: ``{kp, ki}`` for
    the SISO PI, ``{pairs, kp, ki}`` (lists) for a decentralised one."""
    if isinstance(pi, DecentralisedPI):
        return pi.as_dict()
    return {"kp": pi.kp, "ki": pi.ki}


def recorded_decentralised_pi(run_dir, plant: object) -> DecentralisedPI | None:
    """The decentralised PI a training run tuned, from its ``metrics.json`` (``pi``);
    None when it recorded none."""
    try:
        metrics = json.loads((Path(run_dir) / METRICS_FILE).read_text())
        gains = metrics["pi"]
        pairs, kp, ki = gains["pairs"], gains["kp"], gains["ki"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    u0 = getattr(plant, "u0", None) or [0.0] * plant.n_u
    return DecentralisedPI(pairs, kp, ki, plant.u_min, plant.u_max, u0)
