"""Wall time until the greedy policy beats the tuned PI and comes within 5 % of the
model-based optimum.

For each seed it runs the real CLI (``python -m procrl.train seed=<s> [overrides]``),
then reads the run's TensorBoard events: the first ``eval/test_return`` above the PI's
public-test return, and the first at or above ``optimum × 1.05`` (returns are
negative), with their wall time since the process started. The optimum is procrl's own
SOCP controller, the PI the one ``procrl.baselines.pi.tune_pi`` tunes on that plant, both on the
public test protocol. ``--runs`` reads finished runs instead (times then count from
their first evaluation).

Run: ``python benchmarks/time_to_quality.py --seeds 0 1 2 [-- hydra overrides…]``
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hydra import compose, initialize_config_dir
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from procrl.baselines.optimum import OptimalController
from procrl.baselines.pi import PIController, tune_pi
from procrl.baselines.reference import rollout_controllers
from procrl.files import CONF_DIR
from procrl.plant.build import make_plant
from procrl.plant.env import make_eval_env
from procrl.plant.metrics import episode_metrics, summarize
from procrl.plant.protocol import TEST_SETPOINTS, TUNING_SETPOINTS


def reference_returns(overrides: list[str]) -> tuple[float, float]:
    """The optimum's and the tuned PI's public-test returns on the plant the overrides
    give (the paper's by default: -13.73 and -15.37)."""
    plant_overrides = [o for o in overrides if o.startswith("plant")]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        plant = make_plant(compose("config", overrides=plant_overrides).plant)
    pi = tune_pi(plant, TUNING_SETPOINTS)
    scores = []
    for make in (
        lambda: OptimalController(plant),
        lambda: PIController(pi.kp, pi.ki, plant.u_min, plant.u_max),  # one per episode
    ):
        env = make_eval_env(plant, TEST_SETPOINTS)
        rollout = rollout_controllers(env, [make() for _ in TEST_SETPOINTS])
        scores.append(summarize(episode_metrics(rollout))["return"])
    return scores[0], scores[1]


def first_at(events: list, threshold: float, started: float, strictly: bool = False):
    """``(seconds since started, frames)`` of the first evaluation at (or above) the
    threshold, or ``(nan, None)``."""
    hit = next(
        (e for e in events if e.value > threshold or (not strictly and e.value == threshold)), None
    )
    return ((hit.wall_time - started), hit.step) if hit else (float("nan"), None)


def read_run(run_dir: Path, seed: int, started: float | None, threshold: float, pi: float) -> dict:
    events = EventAccumulator(str(run_dir / "tensorboard")).Reload().Scalars("eval/test_return")
    started = events[0].wall_time if started is None else started
    to_quality, frames = first_at(events, threshold, started)
    to_pi, pi_frames = first_at(events, pi, started, strictly=True)
    return {
        "seed": seed,
        "time_to_pi_s": to_pi,
        "pi_frames": pi_frames,
        "time_to_quality_s": to_quality,
        "frames": frames,
        "best_test_return": max(e.value for e in events),
        "final_test_return": events[-1].value,
        "wall_time_s": events[-1].wall_time - started,
        "run_dir": str(run_dir),
    }


def run_seed(seed: int, overrides: list[str], threshold: float, pi: float) -> dict:
    run_dir = Path(tempfile.mkdtemp(prefix=f"procrl-ttq-{seed}-"))
    command = [sys.executable, "-m", "procrl.train", f"seed={seed}", f"hydra.run.dir={run_dir}"]
    started = time.time()
    subprocess.run([*command, "train.progress=false", *overrides], check=True, cwd=run_dir)
    row = read_run(run_dir, seed, started, threshold, pi)
    row["wall_time_s"] = time.time() - started
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--within", type=float, default=0.05, help="fraction of the optimum")
    parser.add_argument(
        "--runs", type=Path, nargs="+", help="finished run dirs to read instead of training"
    )
    parser.add_argument("overrides", nargs="*", help="hydra overrides passed to procrl.train")
    args = parser.parse_args()
    optimum, pi = reference_returns(args.overrides)
    threshold = optimum * (1 + args.within)
    print(
        f"optimum {optimum:.3f}; target return >= {threshold:.3f}; tuned PI {pi:.3f}; "
        f"overrides {args.overrides}"
    )
    if args.runs:
        rows = [read_run(d, i, None, threshold, pi) for i, d in enumerate(args.runs)]
    else:
        rows = [run_seed(seed, args.overrides, threshold, pi) for seed in args.seeds]
    header = (
        "seed",
        "to beat PI [s]",
        "at frames",
        "to quality [s]",
        "at frames",
        "best",
        "final",
        "wall [s]",
    )
    widths = (4, 14, 9, 14, 9, 8, 8, 8)
    print(" ".join(f"{h:>{w}}" for h, w in zip(header, widths, strict=True)))
    for r in rows:
        print(
            f"{r['seed']:>4} {r['time_to_pi_s']:>14.1f} {r['pi_frames']!s:>9} "
            f"{r['time_to_quality_s']:>14.1f} {r['frames']!s:>9} "
            f"{r['best_test_return']:>8.2f} {r['final_test_return']:>8.2f} {r['wall_time_s']:>8.1f}"
        )
    # a seed that never reached the target counts as infinitely slow
    times = [t if t == t else float("inf") for t in (r["time_to_quality_s"] for r in rows)]
    print(f"median time to quality: {statistics.median(times):.1f} s (inf/nan: never reached)")


if __name__ == "__main__":
    main()
