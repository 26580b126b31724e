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

The runtime alone (``--alone``)
    What a target without torch gets: the runtime's wheel (``runtime/``, built here)
    installed into a fresh virtual environment (its seconds, from the registry or pip's
    cache), that environment's installed size against procrl's (every file of the
    distributions each one's requirements reach), the import of the runtime's controller
    in a fresh interpreter (median of 7; with onnxruntime, which ``load`` imports), and a
    controller step's median and 99th percentile there, the loop closed on the plant the
    file records (:class:`procrl_runtime.model_plant.ModelPlant`, set-points stepping
    every 100 samples), for a smoke run of the paper plant (150 units), the column
    (``experiment=woodberry``) and the reactor (``experiment=cstr``), trained and
    exported first (about a minute each).

How to run
    ``python benchmarks/runtime_speed.py --alone`` measures the runtime alone.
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


# the runtime's environment: each measurement in a fresh interpreter of that environment
INSTALLED_SIZE = """
import json, sys
from importlib import metadata
try:
    from packaging.requirements import Requirement
except ImportError:  # a fresh venv has pip's own copy of it alone
    from pip._vendor.packaging.requirements import Requirement
def closure(name, seen):
    key = name.lower().replace("_", "-")
    if key in seen:
        return
    try:
        dist = metadata.distribution(name)
    except metadata.PackageNotFoundError:
        return
    seen[key] = sum(f.locate().stat().st_size for f in dist.files or () if f.locate().is_file())
    for text in dist.requires or ():
        requirement = Requirement(text)
        if requirement.marker is None or requirement.marker.evaluate({"extra": ""}):
            closure(requirement.name, seen)
seen = {}
closure(sys.argv[1], seen)
print(json.dumps(seen))
"""
IMPORT_TIME = """
import time
start = time.perf_counter()
from procrl_runtime import OnnxController
alone = time.perf_counter() - start
import onnxruntime
print(alone, time.perf_counter() - start)
"""
STEP_TIME = """
import json, sys, time
import numpy as np
from procrl_runtime import OnnxController
from procrl_runtime.model_plant import ModelPlant
ctrl, plant = OnnxController.load(sys.argv[1]), ModelPlant.from_file(sys.argv[1])
low, high = json.loads(ctrl.metadata["procrl.setpoint_range"])
rng = np.random.default_rng(0)
times, samples = [], int(sys.argv[2])
ctrl.reset()
measured, setpoint = plant.measured, None
n_y = len(plant.names["y"])
for k in range(samples):
    if k % 100 == 0:
        setpoint = rng.uniform(low, high, n_y)
    y, aux = np.asarray(measured[:n_y]), np.asarray(measured[n_y:])
    given = {"y": y, "setpoint": setpoint, **({"y_aux": aux} if aux.size else {})}
    if not ctrl.vector:
        given = {"y": float(y[0]), "setpoint": float(setpoint[0])}
    start = time.perf_counter_ns()
    u = ctrl.step(**given)
    times.append(time.perf_counter_ns() - start)
    measured = plant.step(np.atleast_1d(u).tolist())
times = np.asarray(times[100:]) / 1e3  # after the first 100 steps: warm
print(json.dumps({"median_us": float(np.median(times)), "p99_us": float(np.percentile(times, 99))}))
"""
ALONE_RUNS = {  # the plants of --alone: the overrides of their smoke runs
    "paper": ["debug=smoke", "network.hidden_size=150"],
    "column": ["experiment=woodberry", "debug=smoke"],
    "reactor": ["experiment=cstr", "debug=smoke"],
}


def in_env(python: Path, code: str, *args: str) -> str:
    return subprocess.run(
        [str(python), "-c", code, *args], check=True, capture_output=True, text=True, timeout=900
    ).stdout.strip()


def runtime_alone(directory: Path, samples: int) -> None:
    """The ``--alone`` report (module docstring)."""
    import json
    import os

    root = Path(__file__).resolve().parents[1]
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
         "--wheel-dir", str(directory / "dist"), str(root / "runtime")],
        check=True, timeout=600,
    )  # fmt: skip
    (wheel,) = (directory / "dist").glob("procrl_runtime-*.whl")
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "venv", str(directory / "venv")], check=True)
    python = directory / "venv" / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "-q", str(wheel)], check=True)
    installed_s = time.perf_counter() - start
    runtime_sizes = json.loads(in_env(python, INSTALLED_SIZE, "procrl-runtime"))
    procrl_sizes = json.loads(in_env(Path(sys.executable), INSTALLED_SIZE, "procrl"))
    runtime_mb, procrl_mb = (sum(s.values()) / 2**20 for s in (runtime_sizes, procrl_sizes))
    largest = sorted(runtime_sizes.items(), key=lambda item: -item[1])[:4]
    print(f"runtime wheel {wheel.name}: a fresh venv with it installed in {installed_s:.1f} s")
    print(
        f"installed: runtime {runtime_mb:.0f} MiB ({len(runtime_sizes)} distributions; "
        + ", ".join(f"{n} {s / 2**20:.0f}" for n, s in largest)
        + f") against procrl {procrl_mb:.0f} MiB ({len(procrl_sizes)} distributions): "
        f"{runtime_mb / procrl_mb:.3f} of it"
    )
    imports = [tuple(map(float, in_env(python, IMPORT_TIME).split())) for _ in range(7)]
    alone, with_onnxruntime = (statistics.median(t[k] for t in imports) for k in (0, 1))
    print(
        f"import procrl_runtime.OnnxController: median {alone * 1e3:.0f} ms "
        f"({with_onnxruntime * 1e3:.0f} ms with onnxruntime)"
    )
    quiet = {**os.environ, "PYTHONWARNINGS": "ignore"}
    for name, overrides in ALONE_RUNS.items():
        run = directory / name
        command = [sys.executable, "-m", "procrl.train", *overrides, f"run_dir={run}"]
        subprocess.run([*command, "logger=none"], check=True, capture_output=True, env=quiet)
        subprocess.run(
            [sys.executable, "-m", "procrl.export", f"run={run}"], check=True, capture_output=True
        )
        step = json.loads(in_env(python, STEP_TIME, str(run / "controller.onnx"), str(samples)))
        print(
            f"{name:8s} ({' '.join(overrides)}): step median {step['median_us']:.0f} us, "
            f"p99 {step['p99_us']:.0f} us over {samples - 100} steps"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", nargs="?", help="run directory (default: train a smoke run)")
    parser.add_argument("--alone", action="store_true", help="the runtime alone (docstring)")
    parser.add_argument("--samples", type=int, default=5100, help="steps per plant (--alone)")
    parser.add_argument("--hidden", type=int, default=150, help="units of the smoke run")
    parser.add_argument("--rounds", type=int, default=5, help="passes over the 8 episodes")
    parser.add_argument("--threads", type=int, default=1, help="torch and onnxruntime threads")
    args = parser.parse_args()
    if args.alone:
        with tempfile.TemporaryDirectory() as temporary:
            runtime_alone(Path(temporary), args.samples)
        return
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
