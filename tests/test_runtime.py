"""The runtime as its own distribution (``runtime/``, ``procrl-runtime``): every module
imports without torch, TorchRL, tensordict or procrl; procrl's old spellings are the
runtime's; the plant a controller records is procrl's plant; and, from the built wheel
in a virtual environment of its own, the loop serves the committed controller
(``tests/data/controller.onnx``) against the runtime's plant server to the set-point,
its log replaying to the same inputs here, beside torch and procrl."""

from __future__ import annotations

import json
import os
import pkgutil
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import procrl_runtime
from procrl_runtime import META_PLANT_MODEL, META_SIGNALS, InternalModel, OnnxController
from procrl_runtime.model_plant import ModelPlant, ModelPlantError
from procrl_runtime.replay import ReplayError, replay

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "data" / "controller.onnx"  # tests/data/README.md: how it is made
RUNTIME_MODULES = sorted(
    f"procrl_runtime.{m.name}" for m in pkgutil.iter_modules(procrl_runtime.__path__)
)
# a finder that refuses the training stack: what an environment without it does
BLOCKED = """
import importlib.abc, sys
class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "torchrl", "tensordict", "procrl"):
            raise ImportError(f"{name} is not installed here")
sys.meta_path.insert(0, Refuse())
"""


def run_python(code: str, *, python: str = sys.executable, cwd: Path | None = None):
    return subprocess.run(
        [python, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )


def test_every_runtime_module_imports_without_the_training_stack():
    imports = "".join(f"import {m}\n" for m in RUNTIME_MODULES)
    code = BLOCKED + imports + "print(sorted(m for m in sys.modules if m.startswith('procrl')))"
    result = run_python(code, cwd=ROOT / "tests")
    assert result.returncode == 0, result.stderr
    loaded = set(eval(result.stdout))  # the modules it holds, none of procrl's
    assert set(RUNTIME_MODULES) <= loaded and all(m.startswith("procrl_runtime") for m in loaded)
    assert len(RUNTIME_MODULES) >= 20  # the controller, its models and the loop, by job


def test_no_runtime_module_holds_more_than_one_job_of_400_lines():
    lengths = {
        m: len(Path(procrl_runtime.__path__[0], f"{m.split('.')[1]}.py").read_text().splitlines())
        for m in RUNTIME_MODULES
    }
    assert max(lengths.values()) < 400, lengths


def test_procrl_s_spellings_are_the_runtime_s():
    import procrl
    import procrl.runtime
    from procrl.deploy import plant_server

    assert procrl.OnnxController is OnnxController is procrl.runtime.OnnxController
    for name in procrl.runtime.__all__:
        assert getattr(procrl.runtime, name) is getattr(procrl_runtime, name), name
    assert plant_server.check_command_line.__module__ == "procrl_runtime.opcua"
    from procrl.plant.cstr import cstr
    from procrl_runtime.cstr import cstr as runtime_cstr

    assert cstr is runtime_cstr


@pytest.mark.slow
@pytest.mark.parametrize(
    ("command", "message"),
    [
        (["-m", "procrl.serve"], "procrl-serve: run=<run dir or .onnx file> is required"),
        (["-m", "procrl.certificate"], "procrl-certificate: out=<stem> is required"),
        (
            ["-m", "procrl_runtime.plant_server", "plant=woodberry"],
            "plant=woodberry: this server serves the plant a controller records, "
            "model=<run dir or controller.onnx>; a procrl plant config is served by "
            "python -m procrl.plant_server plant=woodberry (procrl installed)",
        ),
        (
            [
                "-m",
                "procrl_runtime.plant_server",
                "security=none",
                "endpoint=opc.tcp://127.0.0.1:1/",
            ],
            "model=<run dir or controller.onnx> is required",
        ),
    ],
)
def test_the_commands_answer_in_one_line_under_either_name(command, message, tmp_path):
    result = subprocess.run(
        [sys.executable, *command], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert message in lines[-1] and "Traceback" not in result.stderr, result.stderr


def test_the_exported_file_records_its_plant_and_a_missing_one_is_named(tmp_path):
    plant = ModelPlant.from_file(FIXTURE)
    assert not plant.vector and plant.u_min == [-10.0] and plant.u_max == [30.0]
    assert isinstance(plant.model, InternalModel)  # though the controller has no structure
    # the paper plant, 0.05 z^-3 / (1 - 0.86 z^-1): three samples of dead time, gain 0.357
    outputs = [plant.step([14.0])[0] for _ in range(400)]
    assert outputs[:3] == [0.0, 0.0, pytest.approx(0.7)]
    assert outputs[-1] == pytest.approx(5.0, abs=1e-9)
    with pytest.raises(ModelPlantError, match="no such file"):
        ModelPlant.from_file(tmp_path / "absent.onnx")
    (tmp_path / "broken.onnx").write_bytes(b"not onnx")
    with pytest.raises(ModelPlantError, match="not a readable ONNX file"):
        ModelPlant.from_file(tmp_path / "broken.onnx")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "woodberry", "cstr"])
def test_the_recorded_plant_is_procrl_s_plant(name):
    """The runtime's model plant and procrl's process env (float32) on the same inputs."""
    from hydra import compose, initialize_config_dir

    import procrl.schemas  # noqa: F401  (the plant configs' typed schemas)
    from procrl.deploy.plant_server import SimulatedPlant
    from procrl.files import CONF_DIR
    from procrl.plant.build import make_plant, plant_model

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("plant_server", overrides=["security=none", f"plant={name}"])
    procrl_plant = SimulatedPlant(cfg)
    names = procrl_plant.names if procrl_plant.vector else None
    plant = ModelPlant(plant_model(make_plant(cfg.plant)), signals=names)
    assert plant.names == procrl_plant.names and plant.u == procrl_plant.u
    assert plant.measured == pytest.approx(procrl_plant.measured, rel=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(150):
        u = [
            low + (high - low) * rng.random()
            for low, high in zip(plant.u_min, plant.u_max, strict=True)
        ]
        assert plant.step(u) == pytest.approx(procrl_plant.step(u), rel=1e-6, abs=1e-5)


@pytest.mark.slow
def test_a_plant_of_several_loops_comes_from_its_file_with_its_names(tmp_path):
    from conftest import vector_run
    from procrl.deploy.export import export

    vector_run(tmp_path, "woodberry", "internal_model")
    export(tmp_path)
    plant = ModelPlant.from_file(tmp_path)
    assert plant.vector and plant.names == {"y": ["xD", "xB"], "y_aux": [], "u": ["R", "S"]}
    metadata = OnnxController.load(tmp_path).metadata
    assert json.loads(metadata[META_SIGNALS])["u"] == ["R", "S"] and META_PLANT_MODEL in metadata
    assert plant.step([1.0, 0.0]) == [0.0, 0.0]  # the column's dead times: nothing yet


def test_a_folder_without_its_log_is_not_replayed(tmp_path):
    with pytest.raises(ReplayError, match="is not a serve folder"):
        replay(tmp_path)


# --- the wheel alone ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def runtime_venv(tmp_path_factory) -> Path:
    """A virtual environment holding the runtime's wheel and its dependencies alone:
    ``.ci/run``'s wheel (``PROCRL_RUNTIME_WHEEL``), else one built here."""
    root = tmp_path_factory.mktemp("runtime-alone")
    wheel = os.environ.get("PROCRL_RUNTIME_WHEEL")
    if not wheel:
        subprocess.run(
            [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
             "--wheel-dir", str(root / "dist"), str(ROOT / "runtime")],
            check=True, capture_output=True, timeout=300,
        )  # fmt: skip
        wheel = str(next((root / "dist").glob("procrl_runtime-*.whl")))
    subprocess.run([sys.executable, "-m", "venv", str(root / "venv")], check=True, timeout=300)
    python = root / "venv" / "bin" / "python"
    installed = subprocess.run(
        [str(python), "-m", "pip", "install", "--quiet", wheel],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert installed.returncode == 0, installed.stderr
    return root / "venv"


@pytest.mark.slow
@pytest.mark.realtime
def test_the_runtime_wheel_serves_the_controller_alone_and_its_log_replays_here(
    runtime_venv, tmp_path
):
    from test_serve import SETPOINT, endpoint, free_port, plant_server, samples

    bin_dir = runtime_venv / "bin"
    alone = run_python(
        "import importlib.util as u, procrl_runtime.serve, procrl_runtime.plant_server; "
        "print([m for m in ('torch', 'torchrl', 'tensordict', 'procrl') if u.find_spec(m)])",
        python=str(bin_dir / "python"),
        cwd=tmp_path,
    )
    assert alone.returncode == 0 and alone.stdout.strip() == "[]", alone.stderr
    port, steps, period = free_port(), 200, 0.05
    server = [str(bin_dir / "procrl-plant-server"), f"model={FIXTURE}", "security=none"]
    with plant_server(port, "wait_for_client=true", command=server, period=period):
        served = subprocess.run(
            [str(bin_dir / "procrl-serve"), f"run={FIXTURE}", f"endpoint={endpoint(port)}",
             "security=none", f"period={period}", f"steps={steps}", "start=rest",
             f"hydra.run.dir={tmp_path / 'serve'}"],
            capture_output=True, text=True, timeout=300, cwd=tmp_path,
        )  # fmt: skip
    assert served.returncode == 0, served.stderr
    assert f"{steps} samples (rl {steps}, pi 0, hold 0, faulty 0)" in served.stdout
    rows = samples(tmp_path / "serve")
    assert [r["sample"] for r in rows] == [str(k) for k in range(steps)]
    # the velocity actor from the tuned PI tracks as that PI does: at the set-point
    assert max(abs(r["y"] - SETPOINT) for r in rows[-50:]) < 1e-6
    there = run_python(
        f"from procrl_runtime.replay import main; main([{str(tmp_path / 'serve')!r}])",
        python=str(bin_dir / "python"),
        cwd=tmp_path,
    )
    assert there.returncode == 0 and there.stdout.strip().endswith("= 0"), there.stdout
    # the same loop run by procrl's runtime, beside torch: the same inputs, sample by sample
    here = replay(tmp_path / "serve")
    assert here.samples.tolist() == list(range(steps))
    assert here.largest_difference <= 1e-9
    print(f"replayed beside procrl: max |u_alone - u_procrl| = {here.largest_difference:.3g}")


def test_the_fixture_is_current():
    """The committed controller is in the ONNX format this runtime writes and reads."""
    from procrl_runtime import FORMAT, META_FORMAT, META_VERSION, VERSION

    metadata = OnnxController.load(FIXTURE).metadata
    assert metadata[META_FORMAT] == FORMAT and metadata[META_VERSION] == str(VERSION)
    assert shutil.which("procrl-serve") and shutil.which("procrl-plant-server")
