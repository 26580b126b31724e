"""Wall time until the greedy policy comes within 5 % of the model-based optimum.

For each seed it runs the real CLI (``python -m procrl.train seed=<s> [overrides]``),
then reads the run's TensorBoard events: the first ``eval/test_return`` at or above
``optimum × 1.05`` (returns are negative) and its wall time since the process started.
The optimum is computed by procrl's own SOCP controller on the public test protocol.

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

from procrl.baselines import rollout_controllers
from procrl.envs import make_eval_env
from procrl.files import CONF_DIR
from procrl.metrics import episode_metrics, summarize
from procrl.optimum import OptimalController
from procrl.pipeline import make_plant
from procrl.protocol import TEST_SETPOINTS


def optimum_return(overrides: list[str]) -> float:
    """The optimum's public-test return on the plant the overrides give (the paper's by
    default: -13.73)."""
    plant_overrides = [o for o in overrides if o.startswith("plant")]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        plant = make_plant(compose("config", overrides=plant_overrides).plant)
    env = make_eval_env(plant, TEST_SETPOINTS)
    rollout = rollout_controllers(env, [OptimalController(plant) for _ in TEST_SETPOINTS])
    return summarize(episode_metrics(rollout))["return"]


def run_seed(seed: int, overrides: list[str], threshold: float) -> dict:
    run_dir = Path(tempfile.mkdtemp(prefix=f"procrl-ttq-{seed}-"))
    command = [sys.executable, "-m", "procrl.train", f"seed={seed}", f"hydra.run.dir={run_dir}"]
    started = time.time()
    subprocess.run([*command, "train.progress=false", *overrides], check=True, cwd=run_dir)
    total = time.time() - started
    events = EventAccumulator(str(run_dir / "tensorboard")).Reload().Scalars("eval/test_return")
    reached = next((e for e in events if e.value >= threshold), None)
    return {
        "seed": seed,
        "time_to_quality_s": (reached.wall_time - started) if reached else float("nan"),
        "frames": reached.step if reached else None,
        "best_test_return": max(e.value for e in events),
        "final_test_return": events[-1].value,
        "wall_time_s": total,
        "run_dir": str(run_dir),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--within", type=float, default=0.05, help="fraction of the optimum")
    parser.add_argument("overrides", nargs="*", help="hydra overrides passed to procrl.train")
    args = parser.parse_args()
    optimum = optimum_return(args.overrides)
    threshold = optimum * (1 + args.within)
    print(f"optimum {optimum:.3f}; target return >= {threshold:.3f}; overrides {args.overrides}")
    rows = [run_seed(seed, args.overrides, threshold) for seed in args.seeds]
    header = ("seed", "to quality [s]", "at frames", "best", "final", "wall [s]")
    print(" ".join(f"{h:>{w}}" for h, w in zip(header, (4, 14, 9, 8, 8, 8), strict=True)))
    for r in rows:
        print(
            f"{r['seed']:>4} {r['time_to_quality_s']:>14.1f} {r['frames']!s:>9} "
            f"{r['best_test_return']:>8.2f} {r['final_test_return']:>8.2f} {r['wall_time_s']:>8.1f}"
        )
    # a seed that never reached the target counts as infinitely slow
    times = [t if t == t else float("inf") for t in (r["time_to_quality_s"] for r in rows)]
    print(f"median time to quality: {statistics.median(times):.1f} s (inf/nan: never reached)")


if __name__ == "__main__":
    main()
