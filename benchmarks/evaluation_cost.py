"""Seconds per greedy evaluation, and per 10 000 collected frames, of the default run.

- Evaluation: procrl's ``Evaluator`` (validation and public test as one batched rollout
  of 13 plant copies) against the two separate rollouts it replaced, in alternating
  blocks in one process (the machine's speed drifts; both see the same conditions).
- Collection: the default ``Collector`` alone (8 plant copies, the untrained actor with
  its exploration noise, the first ``algo.init_random_frames`` uniformly random), no
  updates.

Run: ``python benchmarks/evaluation_cost.py``
"""

from __future__ import annotations

import time

import torch
from hydra import compose, initialize_config_dir
from update_throughput import rates  # this folder's: alternating blocks, medians

from procrl.config import Settings
from procrl.files import CONF_DIR
from procrl.plant.env import make_protocol_env
from procrl.plant.metrics import evaluate_policy
from procrl.plant.protocol import TEST, VALIDATION
from procrl.rl.pipeline import setup


def main() -> None:
    torch.set_num_threads(1)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["run_dir=/tmp/procrl-evaluation-benchmark"])
    s = setup(cfg, Settings.from_config(cfg))
    policy, evaluator = s.greedy_policy, s.evaluator
    plant = evaluator.protocol_envs[0][0].base_env.plant
    separate = [make_protocol_env(plant, p, d_y=2, d_a=2) for p in (VALIDATION, TEST)]

    def batched() -> None:
        evaluator.evaluate(policy)

    def two_rollouts() -> None:
        for env in separate:
            evaluate_policy(env, policy, TEST.steps)

    ours, theirs, _ = rates(batched, two_rollouts, 4)  # calls per second
    print(
        f"evaluation: batched {1 / ours:.3f} s, two rollouts {1 / theirs:.3f} s "
        "(median of 5 alternating blocks of 4)"
    )
    start, frames = time.perf_counter(), 0
    for batch in s.collector:
        frames += batch.numel()
        if frames >= 10_000:
            break
    elapsed = time.perf_counter() - start
    steps = frames / cfg.env.num_envs
    print(
        f"collection: {elapsed:.1f} s per {frames} frames "
        f"({1000 * elapsed / steps:.2f} ms per step of {cfg.env.num_envs} plant copies)"
    )
    s.collector.shutdown()


if __name__ == "__main__":
    main()
