"""Time per control step: ``Controller.step`` (torch) against ``OnnxController.step``.

What it measures
    One call of ``step(y=…, setpoint=…)``, window and input-history bookkeeping
    included, of the run's shipped controller (``controller.pt``) and of its ONNX
    export (``procrl.export``, run by ``procrl_runtime.OnnxController``). The inputs are
    the public test protocol's (``procrl.plant.protocol.TEST``: 8 set-points, 200 steps each
    from rest) on the paper plant, the loop closed by the torch controller, recorded
    once and replayed to both. One block is one episode (``reset`` and 200 steps);
    blocks of the two alternate, so a drift of the machine's speed hits both. It prints
    the median per-call time of each and their ratio (and, for a controller with an
    internal model, the ONNX step again with its drift monitor off, in the same
    alternation: what the monitor costs), and the largest difference of
    their inputs over the replay. A run of a plant with several loops or an ODE plant
    (``experiment=woodberry``, ``experiment=cstr``) is replayed on its own test
    set-points (``procrl.plant.build.make_protocols``), its loop closed by the torch
    controller in the plant's env; both controllers then step with arrays.

How to run
    ``python benchmarks/runtime_speed.py`` trains a smoke run (``debug=smoke`` with the
    default network size, ``network.hidden_size=150``) into a temporary folder first
    (about 30 s); ``python benchmarks/runtime_speed.py <run dir>`` times that run
    instead. The export goes to a temporary file (the run directory is not written).
    ``--threads`` sets torch's threads and onnxruntime's intra-op threads (1 by
    default, as procrl.train and procrl.runtime use).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime
import torch

from procrl.config import build, load_run_config
from procrl.deploy.export import export
from procrl.files import CONFIG_FILE
from procrl.plant.build import make_plant, make_protocols
from procrl.plant.env import make_protocol_env
from procrl.plant.lti import PlantSpec
from procrl.plant.protocol import TEST
from procrl.rl.controller import Controller
from procrl.rl.evaluation import controller_policy
from procrl_runtime import OnnxController

PAPER = PlantSpec(num=[0.05], den=[1, -0.86, 0, 0], dt=1.0, u_min=-10.0, u_max=30.0)


def episodes(ctrl: Controller) -> list[list[tuple[float, float]]]:
    """The ``(y, setpoint)`` of every step of the public test, the loop closed by ``ctrl``."""
    a, b, c, _ = PAPER.state_space()
    recorded = []
    for setpoint in TEST.setpoints:
        x = np.zeros((a.shape[0], 1))
        ctrl.reset()
        samples = []
        for _ in range(TEST.steps):
            y = float((c @ x)[0, 0])
            samples.append((y, setpoint))
            x = a @ x + b * ctrl.step(y=y, setpoint=setpoint)
        recorded.append(samples)
    return recorded


def vector_episodes(ctrl: Controller, run: Path) -> list[list[dict]]:
    """The keyword arguments of every ``step`` of the run's own test, the loop closed by
    ``ctrl`` in the plant's env (a plant with several loops or an ODE plant)."""
    run_cfg = load_run_config(run / CONFIG_FILE)
    plant = make_plant(run_cfg.plant)
    _, test = make_protocols(plant, build(run_cfg.setpoint))
    env = make_protocol_env(
        plant, test, d_y=ctrl.d_y, d_a=ctrl.d_a, padding=ctrl.spec.window_padding, model=ctrl.model
    )
    with torch.no_grad():
        rollout = env.rollout(test.steps, controller_policy(ctrl), break_when_any_done=False)
    aux = "y_aux" in rollout
    return [
        [
            {
                "y": rollout[k, t]["y"].numpy(),
                "setpoint": rollout[k, t]["setpoint"].numpy(),
                **({"y_aux": rollout[k, t]["y_aux"].numpy()} if aux else {}),
            }
            for t in range(test.steps)
        ]
        for k in range(rollout.shape[0])
    ]


def block(ctrl: Controller | OnnxController, samples: list) -> float:
    """Seconds per step over one episode."""
    step = ctrl.step
    start = time.perf_counter()
    ctrl.reset()
    for sample in samples:
        step(**sample) if isinstance(sample, dict) else step(y=sample[0], setpoint=sample[1])
    return (time.perf_counter() - start) / len(samples)


def largest_difference(ctrl: Controller, runtime: OnnxController, recorded) -> float:
    worst = 0.0
    for samples in recorded:
        ctrl.reset()
        runtime.reset()
        for sample in samples:
            given = sample if isinstance(sample, dict) else {"y": sample[0], "setpoint": sample[1]}
            u = ctrl.step(**given)
            worst = max(worst, float(np.max(np.abs(runtime.step(**given) - u))))
    return worst


def train_smoke(directory: Path, hidden: int) -> Path:
    run = directory / "run"
    command = [sys.executable, "-m", "procrl.train", "debug=smoke", f"run_dir={run}"]
    overrides = [f"network.hidden_size={hidden}", "logger=none"]
    print(f"training: {' '.join(command[1:] + overrides)}", flush=True)
    subprocess.run([*command, *overrides], check=True, capture_output=True, timeout=900)
    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", nargs="?", help="run directory (default: train a smoke run)")
    parser.add_argument("--hidden", type=int, default=150, help="units of the smoke run")
    parser.add_argument("--rounds", type=int, default=5, help="passes over the 8 episodes")
    parser.add_argument("--threads", type=int, default=1, help="torch and onnxruntime threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as temporary:
        run = Path(args.run) if args.run else train_smoke(Path(temporary), args.hidden)
        onnx_file, _ = export(run, Path(temporary) / "controller.onnx")
        ctrl = Controller.load(run)
        runtime = OnnxController.load(onnx_file, threads=args.threads)
        recorded = vector_episodes(ctrl, run) if ctrl.vector else episodes(ctrl)
        worst = largest_difference(ctrl, runtime, recorded)
        for samples in recorded[:2]:  # warm-up
            block(ctrl, samples)
            block(runtime, samples)
        times: dict[str, list[float]] = {"torch": [], "onnx": [], "onnx_alone": []}
        monitor = runtime.drift  # the drift monitor beside its internal model (or None)
        for _ in range(args.rounds):
            for samples in recorded:
                times["torch"].append(block(ctrl, samples))
                times["onnx"].append(block(runtime, samples))
                if monitor is not None:  # the same controller with its monitor off
                    runtime.drift = None
                    times["onnx_alone"].append(block(runtime, samples))
                    runtime.drift = monitor
    torch_s, onnx_s = (statistics.median(times[k]) for k in ("torch", "onnx"))
    print(
        f"run {run} ({ctrl.spec.kind} {ctrl.spec.cell if ctrl.spec.kind == 'recurrent' else ''}"
        f" {ctrl.spec.hidden_size} units, {ctrl.spec.actor} actor, d_y={ctrl.d_y}, "
        f"d_a={ctrl.d_a}); torch {torch.__version__}, onnxruntime {onnxruntime.__version__}, "
        f"{args.threads} thread(s)"
    )
    steps = len(recorded[0])
    print(f"blocks: {len(times['torch'])} episodes of {steps} steps each, alternating")
    print(f"Controller.step      median {torch_s * 1e6:8.1f} us per call")
    print(f"OnnxController.step  median {onnx_s * 1e6:8.1f} us per call")
    print(f"ratio (torch / onnx) {torch_s / onnx_s:8.1f}")
    if times["onnx_alone"]:
        alone = statistics.median(times["onnx_alone"])
        print(
            f"OnnxController.step without its drift monitor: median {alone * 1e6:.1f} us "
            f"(the monitor: {(onnx_s - alone) * 1e6:.1f} us per call)"
        )
    print(f"max |u_onnx - u_torch| over the replay: {worst:.3g}")


if __name__ == "__main__":
    main()
