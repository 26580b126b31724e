"""What the window of past inputs and the prediction cost a training run, per frame.

What it measures
    For a plant with a long dead time (default: ``plant=fopdt plant.delay=8``, 0.5/(10 s +
    1) with 8 samples of dead time, whose inputs in flight fill a window of 9), procrl's
    training setup for each arm, then rounds of what a run does for 200 frames: one
    collector batch (8 plant copies, the exploring actor, the internal model) and its
    ``algo.updates_per_frame × 200`` updates (replay sample, DDPG loss, both Adams, the
    targets, the average). The arms run in alternating rounds, so a change of machine
    speed hits them all; the figure is each arm's median seconds per frame and its ratio
    to the first arm's (``paper_window``: the paper's two past inputs).

How to run
    ``python benchmarks/window_cost.py [--rounds 5] [--plant fopdt plant.delay=8]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from hydra import compose, initialize_config_dir

from procrl.config import Settings
from procrl.files import CONF_DIR
from procrl.rl.data import transitions
from procrl.rl.pipeline import setup
from procrl.rl.train import update

ARMS = {
    "paper_window": ["state.d_a=2"],
    "default": [],  # every input in flight
    "predict": ["structure.predict=true"],
}


def arm_setup(plant: list[str], overrides: list[str]):
    """The training setup of an arm, its buffer holding a first batch."""
    words = ["run_dir=/tmp/procrl-window-benchmark", "algo.init_random_frames=200", *plant]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[*words, *overrides])
    s = setup(cfg, Settings.from_config(cfg))
    batches = iter(s.collector)
    s.buffer.extend(transitions(next(batches), s.d_a, 0.1))
    return s, batches


def frames_round(s, batches) -> float:
    """Seconds per frame of one collector batch and its updates."""
    start = time.perf_counter()
    batch = next(batches)
    s.buffer.extend(transitions(batch, s.d_a, 0.1))
    updates = round(s.settings.algo.updates_per_frame * batch.numel())
    for _ in range(updates):
        update(s, s.buffer.sample(), True)
    return (time.perf_counter() - start) / batch.numel()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--plant", nargs="+", default=["plant=fopdt", "plant.delay=8"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    arms = {name: arm_setup(args.plant, overrides) for name, overrides in ARMS.items()}
    for name, (s, _) in arms.items():
        print(f"{name}: d_a = {s.d_a}")
    for s, batches in arms.values():  # warm up
        frames_round(s, batches)
    times = {name: [] for name in arms}
    for _ in range(args.rounds):
        for name, (s, batches) in arms.items():
            times[name].append(frames_round(s, batches))
    first = statistics.median(times[next(iter(times))])
    for name, values in times.items():
        median = statistics.median(values)
        print(f"{name}: {1e3 * median:.2f} ms per frame, {median / first:.3f}× the first")
    for s, _ in arms.values():
        s.collector.shutdown()


if __name__ == "__main__":
    main()
