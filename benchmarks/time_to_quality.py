"""Training seconds and frames until the greedy policy beats the tuned PI, comes 70 % of
the way from the PI to the model-based optimum, and within 5 % and 3 % of the optimum.

For each seed it runs the real CLI (``python -m procrl.train seed=<s> [overrides]``),
one run after another so that each has the machine to itself, with greedy evaluations
every ``--every`` frames. It then reads the run's TensorBoard events: ``eval/test_return``
(the run's public test) and ``time/training_s`` (the loop's seconds without its
evaluations) at each evaluation, and the run's own comparison (``metrics.json``: the
tuned PI and the optimum on the same test protocol). ``--runs`` reads finished runs
instead; ``--plateau P`` replays where ``train.plateau_frames=P`` would have stopped
each run. Returns are negative: "within 5 %" is a return at or above ``optimum × 1.05``.

Run: ``python benchmarks/time_to_quality.py --seeds 0 1 2 [--out DIR] [-- hydra overrides…]``,
e.g. ``-- experiment=woodberry`` for the column.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from procrl.baselines.reference import OPTIMUM, PI

# (label, the return to reach given the optimum's and the PI's)
TARGETS = (
    ("PI", lambda optimum, pi: pi),
    ("70 %", lambda optimum, pi: pi + 0.7 * (optimum - pi)),
    ("5 %", lambda optimum, pi: optimum * 1.05),
    ("3 %", lambda optimum, pi: optimum * 1.03),
)


def references(metrics: dict, run_dir: Path) -> tuple[float, float]:
    """The optimum's and the tuned PI's test returns from the run's own comparison."""
    if "comparison" not in metrics:
        raise SystemExit(f"{run_dir} has no comparison: train it with train.baselines=true")
    mean = metrics["comparison"]["mean"]
    return mean[OPTIMUM]["return"], mean[PI]["return"]


def evaluations(run_dir: Path) -> dict[str, dict[int, float]]:
    """The run's validation and test returns and training seconds, by frame, at each
    evaluation (TensorBoard events, read once)."""
    events = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"scalars": 0}).Reload()
    keys = {"validation": "eval/return", "test": "eval/test_return", "seconds": "time/training_s"}
    return {name: {e.step: e.value for e in events.Scalars(key)} for name, key in keys.items()}


def read_run(run_dir: Path, seed: int | str) -> dict:
    series = evaluations(run_dir)
    tests, training_s = series["test"], series["seconds"]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    optimum, pi = references(metrics, run_dir)
    row = {
        "seed": seed,
        "optimum": optimum,
        "pi": pi,
        "shipped_test": metrics["best"]["test"]["return"],
        "shipped_frames": metrics["best"]["frames"],
        "training_s": training_s.get(metrics["frames"], math.nan),
        "loop_s": metrics["wall_time_s"],
        "series": series,
    }
    for label, target in TARGETS:
        threshold = target(optimum, pi)
        # strictly ahead of the PI; at or above the other thresholds
        hit = next(
            (
                f
                for f, r in sorted(tests.items())
                if r > threshold or (label != "PI" and r == threshold)
            ),
            None,
        )
        row[label] = (training_s.get(hit, math.nan), hit) if hit is not None else (math.nan, None)
    return row


def plateau_stop(series: dict, plateau: int) -> tuple[int | None, float, int, float]:
    """Where ``train.plateau_frames=plateau`` would have stopped a run, replayed over its
    validation returns (a stop changes nothing before it): ``(frames or None, training
    seconds, frames of the controller it ships, that controller's test return)``."""
    validation = series["validation"]
    frames = sorted(validation)
    best, best_frames, stop = -math.inf, frames[0], None
    for f in frames:
        if validation[f] > best:
            best, best_frames = validation[f], f
        if f - best_frames >= plateau and f < frames[-1]:
            stop = f
            break
    seconds = math.nan if stop is None else series["seconds"].get(stop, math.nan)
    return stop, seconds, best_frames, series["test"][best_frames]


def run_seed(seed: int, overrides: list[str], every: int, out: Path | None) -> dict:
    if out is None:
        run_dir = Path(tempfile.mkdtemp(prefix=f"procrl-ttq-{seed}-"))
    else:
        run_dir = (out / str(seed)).resolve()
        run_dir.mkdir(parents=True, exist_ok=False)  # never mixes two runs' events
    command = [sys.executable, "-m", "procrl.train", f"seed={seed}", f"hydra.run.dir={run_dir}"]
    command += ["train.progress=false", f"train.eval_every_frames={every}", *overrides]
    started = time.perf_counter()
    subprocess.run(command, check=True, cwd=run_dir)
    row = read_run(run_dir, seed)
    row["process_s"] = time.perf_counter() - started
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--every", type=int, default=1000, help="frames between evaluations")
    parser.add_argument(
        "--runs", type=Path, nargs="+", help="finished run dirs to read instead of training"
    )
    parser.add_argument("--out", type=Path, help="keep the runs in OUT/<seed> (default: temp dirs)")
    parser.add_argument(
        "--plateau", type=int, nargs="*", default=[], help="replay train.plateau_frames=P"
    )
    parser.add_argument("overrides", nargs="*", help="hydra overrides passed to procrl.train")
    args = parser.parse_args()
    if args.runs:
        rows = [read_run(d, d.name) for d in args.runs]
    else:
        rows = [run_seed(seed, args.overrides, args.every, args.out) for seed in args.seeds]
    print(f"overrides {args.overrides}; evaluations every {args.every} frames")
    print("seconds: the training loop's, evaluations left out; (frames) at the first evaluation")
    header = ["seed", "optimum", "PI", *(f"to {label}" for label, _ in TARGETS)]
    header += ["shipped", "gap", "training s", "loop s", "process s"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        cells = [str(r["seed"]), f"{r['optimum']:.2f}", f"{r['pi']:.2f}"]
        for label, _ in TARGETS:
            seconds, frames = r[label]
            cells.append(f"{seconds:.0f} s ({frames})" if frames is not None else "never")
        gap = 100 * (r["optimum"] - r["shipped_test"]) / abs(r["optimum"])
        cells += [
            f"{r['shipped_test']:.2f} @ {r['shipped_frames']}",
            f"{gap:.1f} %",
            f"{r['training_s']:.0f}",
            f"{r['loop_s']:.0f}",
            f"{r['process_s']:.0f}" if "process_s" in r else "-",
        ]
        print("| " + " | ".join(cells) + " |")
    for r in rows:
        for plateau in args.plateau:
            stop, seconds, shipped, test = plateau_stop(r["series"], plateau)
            where = "never stops" if stop is None else f"stops at {stop} frames ({seconds:.0f} s)"
            print(
                f"seed {r['seed']}: train.plateau_frames={plateau} {where} and ships frame "
                f"{shipped}, test {test:.2f}"
            )
    for label, _ in TARGETS:
        # a seed that never reached the target counts as infinitely slow
        times = [r[label][0] if r[label][1] is not None else math.inf for r in rows]
        print(f"median training seconds to {label}: {statistics.median(times):.1f}")


if __name__ == "__main__":
    main()
