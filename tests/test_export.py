"""ONNX export (procrl.export) and the torch-free runtime (procrl_runtime).

The fast tests export fresh (untrained) actors of each network and window once per
module and drive handmade ONNX graphs; the slow ones close the public test protocol's
loops with both controllers of the session's two smoke runs (conftest), one of them
trained and exported with the command line.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from onnx import TensorProto, helper

import procrl
import procrl.deploy.export
from conftest import PAPER, copy_of
from procrl.deploy.export import cli, export
from procrl.files import BEST_FILE
from procrl.plant.lti import PlantSpec
from procrl.plant.protocol import TEST
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl.rl.controller import Controller
from procrl.rl.networks import Dims, NetworkSpec
from procrl_runtime import FORMAT, ONNX_FILE, OnnxController

ROOT = Path(__file__).resolve().parents[1]
TOLERANCE = 1e-5  # |u_onnx - u_torch| [u unit], at every step
MODEL = make_internal_model(PlantSpec(**PAPER), StructureSpec())
PREDICTED = make_internal_model(PlantSpec(**PAPER), StructureSpec(predict=True))
FRESH = {  # fresh actors: network, d_y, d_a, internal model
    "velocity-lstm": (NetworkSpec(hidden_size=8, actor="velocity"), 2, 2, None),
    "absolute-gru-no-history": (
        NetworkSpec(cell="gru", hidden_size=8, actor="absolute"),
        3,
        0,
        None,
    ),
    "absolute-lstm-internal-model": (NetworkSpec(hidden_size=8, actor="absolute"), 2, 2, MODEL),
    "absolute-lstm-predicted": (NetworkSpec(hidden_size=8, actor="absolute"), 2, 2, PREDICTED),
    # a longer window and input history; the feed-forward actor
    "velocity-gru-dy4-da3": (NetworkSpec(cell="gru", hidden_size=8, actor="velocity"), 4, 3, None),
    "absolute-mlp": (NetworkSpec(kind="mlp", hidden_size=8, actor="absolute"), 2, 2, None),
}


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """Controller.step on one thread, as procrl.train runs: on a busy 2-core machine
    torch's default threads made the LSTM call about 100 times slower."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def fresh_run(directory: Path, spec: NetworkSpec, d_y: int, d_a: int, model=None) -> Path:
    """A run directory holding only the controller file of a fresh actor (seed 0)."""
    torch.manual_seed(0)
    dims = Dims(d_y + 1, n_features=2, d_a=d_a, n_u=1, u_min=-10.0, u_max=30.0, y_scale=5.0)
    ctrl = Controller(spec.make_actor(dims), spec, dims, {"frames": 0}, model)
    ctrl.save(directory / BEST_FILE)
    return directory


class FreshRuns(dict):
    """Run directories of the fresh actors, each exported to its controller.onnx when a
    test first asks for it (an export takes a second: a test pays for the ones it uses)."""

    def __init__(self, tmp_path_factory) -> None:
        super().__init__()
        self.tmp_path_factory = tmp_path_factory

    def __missing__(self, name: str) -> Path:
        spec, d_y, d_a, model = FRESH[name]
        run = fresh_run(self.tmp_path_factory.mktemp(name), spec, d_y, d_a, model)
        path, worst = export(run)
        assert path == run / ONNX_FILE and worst < 1e-4
        self[name] = run
        return run


@pytest.fixture(scope="module")
def fresh(tmp_path_factory) -> FreshRuns:
    return FreshRuns(tmp_path_factory)


def closed_loop(ctrl: Controller, runtime: OnnxController, plant: PlantSpec | None = None) -> float:
    """Largest |u_onnx - u_torch| over the public test protocol: ``plant`` (the paper
    plant) from rest in float64 under ``ctrl``, its y sequence fed to ``runtime`` too."""
    a, b, c, d = (plant or PlantSpec(**PAPER)).state_space()
    assert not d.any()
    worst = 0.0
    for setpoint in TEST.setpoints:
        x = np.zeros((a.shape[0], 1))
        ctrl.reset()
        runtime.reset()
        for _ in range(TEST.steps):
            y = float((c @ x)[0, 0])
            u = ctrl.step(y=y, setpoint=setpoint)
            worst = max(worst, abs(runtime.step(y=y, setpoint=setpoint) - u))
            x = a @ x + b * u
    return worst


# --- the exported file --------------------------------------------------------------


def test_the_file_holds_the_graph_alone_and_what_the_runtime_needs(fresh):
    run = fresh["velocity-lstm"]
    assert sorted(p.name for p in run.iterdir()) == ["controller.onnx", "controller.pt"]
    model = onnx.load(run / ONNX_FILE)
    onnx.checker.check_model(model)
    shapes = {
        v.name: [d.dim_value for d in v.type.tensor_type.shape.dim]
        for v in (*model.graph.input, *model.graph.output)
    }
    # inputs and output only, static batch 1: no state goes in or out of a call
    assert shapes == {"window": [1, 3, 2], "u_history": [1, 2, 1], "u": [1, 1]}
    meta = {p.key: p.value for p in model.metadata_props}
    ctrl = Controller.load(run)
    assert meta["procrl.format"] == FORMAT and meta["procrl.format_version"] == "4"
    assert "procrl.structure" not in meta  # the actor alone
    assert json.loads(meta["procrl.dims"]) == ctrl.dims.as_dict()
    assert json.loads(meta["procrl.network"]) == ctrl.spec.as_dict()
    assert meta["procrl.window_padding"] == "rest"
    assert (json.loads(meta["procrl.u_min"]), json.loads(meta["procrl.u_max"])) == (-10, 30)
    assert meta["procrl.version"] == procrl.__version__
    assert meta["procrl.source_run"] == str(run.resolve())
    assert meta["procrl.source_controller"] == "controller.pt"
    assert json.loads(meta["procrl.training"]) == {"frames": 0}


@pytest.mark.parametrize(("actor", "push"), [("absolute", 1), ("absolute", -1), ("velocity", 1)])
def test_the_exported_graph_clips_its_output_to_the_input_bounds(tmp_path, actor, push):
    """Actors driven far past a bound (the absolute one by its output bias, the velocity
    one by a large error at u_{t-1} = u_max): the graph itself, as a PLC or any other
    ONNX runtime runs it (not OnnxController, which clips again), returns the bound."""
    import onnxruntime

    torch.manual_seed(0)
    dims = Dims(3, n_features=2, d_a=2, n_u=1, u_min=-10.0, u_max=30.0, y_scale=5.0)
    spec = NetworkSpec(kind="mlp", hidden_size=8, actor=actor)
    network = spec.make_actor(dims)
    window, history = np.zeros((1, 3, 2), np.float32), np.zeros((1, 2, 1), np.float32)
    if actor == "absolute":
        last = [m for m in network.modules() if isinstance(m, torch.nn.Linear)][-1]
        with torch.no_grad():
            last.bias.fill_(1e3 * push)
    else:
        window[..., 1], history[:] = 50.0, 30.0  # e = 50 at the upper bound
    Controller(network, spec, dims, {"frames": 0}).save(tmp_path / BEST_FILE)
    path, _ = export(tmp_path)
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (u,) = session.run(["u"], {"window": window, "u_history": history})
    assert float(u.reshape(-1)[0]) == (30.0 if push > 0 else -10.0)


def test_a_controller_without_past_inputs_has_the_window_as_only_input(fresh):
    model = onnx.load(fresh["absolute-gru-no-history"] / ONNX_FILE)
    assert [v.name for v in model.graph.input] == ["window"]
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["procrl.window_padding"] == "same"


@pytest.mark.parametrize("name", sorted(FRESH))
def test_fresh_actors_agree_with_torch_in_closed_loop(fresh, name):
    run = fresh[name]
    worst = closed_loop(Controller.load(run), OnnxController.load(run))
    print(f"{name}: max |u_onnx - u_torch| = {worst:.3g}")
    assert worst < TOLERANCE


def test_the_internal_model_travels_in_the_file_and_the_runtime_steps_it(fresh):
    """The model and trim beside the graph: the runtime's window is (ŷ, sp - y + z), as
    Controller's, on the nominal plant and on one whose gain drifted (the trim works)."""
    run = fresh["absolute-lstm-internal-model"]
    meta = {p.key: p.value for p in onnx.load(run / ONNX_FILE).metadata_props}
    assert json.loads(meta["procrl.structure"]) == MODEL.as_dict()
    ctrl, runtime = Controller.load(run), OnnxController.load(run)
    assert runtime.model.as_dict() == MODEL.as_dict()
    drifted = PlantSpec(**PAPER).perturbed(gain=1.25)
    assert closed_loop(ctrl, runtime, drifted) < TOLERANCE
    assert runtime.model.trim == pytest.approx(ctrl.model.trim) and ctrl.model.trim != 0


def test_the_prediction_travels_in_the_file_and_the_runtime_steps_it(fresh):
    """A controller trained on the model's output over its dead time: the graph reads
    the same window in the runtime, on the nominal and on a drifted plant."""
    run = fresh["absolute-lstm-predicted"]
    meta = {p.key: p.value for p in onnx.load(run / ONNX_FILE).metadata_props}
    assert json.loads(meta["procrl.structure"])["predict"] is True
    ctrl, runtime = Controller.load(run), OnnxController.load(run)
    assert runtime.model.predict and runtime.model.horizon == 2
    for plant in (PlantSpec(**PAPER), PlantSpec(**PAPER).perturbed(gain=1.25, delay=1)):
        assert closed_loop(ctrl, runtime, plant) < TOLERANCE


def test_resume_rests_the_model_at_the_held_input_and_keeps_the_trim(fresh):
    runtime = OnnxController.load(fresh["absolute-lstm-internal-model"])
    for y in (0.0, 0.0, 0.0, 0.5, 1.5, 2.5):
        runtime.step(y=y, setpoint=3.0)
    trim = runtime.model.trim
    runtime.resume(y=2.0, setpoint=3.0, u=7.0)
    gain = PlantSpec(**PAPER).steady_state_gain
    assert runtime.model.y_model == pytest.approx(gain * 7.0)
    assert runtime.model.trim == trim
    window = runtime.state.window[0]
    np.testing.assert_allclose(window, [[gain * 7.0, 1.0 + trim]] * 3, rtol=1e-6)
    x = runtime.model.x.copy()
    runtime.hold(7.0)  # at rest at 7: holding it moves nothing
    np.testing.assert_allclose(runtime.model.x, x, atol=1e-12)
    runtime.hold(9.0)  # a sensor fault held 9: the model follows, the trim stays
    assert runtime.model.u_last == 9.0 and runtime.model.trim == trim
    moved = runtime.model.x.copy()
    runtime.resume(y=2.0, setpoint=3.0, u=9.0, keep_model=True)
    np.testing.assert_array_equal(runtime.model.x, moved)


def test_out_and_controller_choose_the_file_read_and_written(fresh, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "controller_final.pt").write_bytes((fresh["velocity-lstm"] / BEST_FILE).read_bytes())
    out = tmp_path / "deep" / "er" / "final.onnx"
    path, _ = export(run, out, controller="controller_final.pt")
    assert path == out and out.is_file()
    runtime = OnnxController.load(out)
    assert runtime.metadata["procrl.source_controller"] == "controller_final.pt"
    assert not list(out.parent.glob(".*.tmp"))  # the temporary file was renamed


@pytest.mark.slow
def test_a_file_that_fails_the_check_is_not_written(fresh, tmp_path, monkeypatch):
    monkeypatch.setattr(procrl.deploy.export, "CHECK_TOLERANCE", -1.0)  # no file can pass
    with pytest.raises(RuntimeError, match="disagrees with the torch actor"):
        export(fresh["velocity-lstm"], tmp_path / "c.onnx")
    assert list(tmp_path.iterdir()) == []


# --- the runtime on handmade graphs ---------------------------------------------------


def handmade(path: Path, *, term: str, padding: str, d_a: int, u_max: float = 15.0) -> Path:
    """A procrl ONNX file whose u is ``10 * oldest y`` (term="y") or ``oldest past
    input + 1`` (term="u"), unclipped: what the runtime alone makes of it."""
    window_size = 3
    inputs = [helper.make_tensor_value_info("window", TensorProto.FLOAT, [1, window_size, 2])]
    if d_a:
        inputs.append(helper.make_tensor_value_info("u_history", TensorProto.FLOAT, [1, d_a, 1]))
    source = "window" if term == "y" else "u_history"
    constants = [
        helper.make_tensor("starts", TensorProto.INT64, [3], [0, 0, 0]),
        helper.make_tensor("ends", TensorProto.INT64, [3], [1, 1, 1]),
        helper.make_tensor("shape", TensorProto.INT64, [2], [1, 1]),
        helper.make_tensor("gain", TensorProto.FLOAT, [], [10.0 if term == "y" else 1.0]),
        helper.make_tensor("offset", TensorProto.FLOAT, [], [0.0 if term == "y" else 1.0]),
    ]
    nodes = [
        helper.make_node("Slice", [source, "starts", "ends"], ["first"]),
        helper.make_node("Reshape", ["first", "shape"], ["flat"]),
        helper.make_node("Mul", ["flat", "gain"], ["scaled"]),
        helper.make_node("Add", ["scaled", "offset"], ["u"]),
    ]
    output = helper.make_tensor_value_info("u", TensorProto.FLOAT, [1, 1])
    graph = helper.make_graph(nodes, "handmade", inputs, [output], constants)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 20)])
    model.ir_version = 10
    dims = Dims(window=window_size, n_features=2, d_a=d_a, n_u=1, u_min=-10.0, u_max=u_max)
    helper.set_model_props(
        model,
        {
            "procrl.format": FORMAT,
            "procrl.format_version": "1",
            "procrl.dims": json.dumps(dims.as_dict()),
            "procrl.window_padding": padding,
            "procrl.u_min": "-10.0",
            "procrl.u_max": json.dumps(u_max),
        },
    )
    onnx.save(model, path)
    return path


def steps(runtime: OnnxController, ys: list[float], setpoint: float = 1.0) -> list[float]:
    return [runtime.step(y=y, setpoint=setpoint) for y in ys]


def test_rest_padding_starts_the_window_at_zero_and_u_is_clipped(tmp_path):
    runtime = OnnxController.load(handmade(tmp_path / "y.onnx", term="y", padding="rest", d_a=0))
    assert steps(runtime, [1.0, 2.0, 3.0, 4.0]) == [0.0, 0.0, 10.0, 15.0]  # 20 → u_max
    runtime.reset()
    assert steps(runtime, [-3.0, 1.0, 1.0]) == [0.0, 0.0, -10.0]  # -30 → u_min


def test_same_padding_repeats_the_first_sample(tmp_path):
    path = handmade(tmp_path / "y.onnx", term="y", padding="same", d_a=2)
    runtime = OnnxController.load(path)
    assert steps(runtime, [0.5, 2.0, 3.0, 1.2]) == [5.0, 5.0, 5.0, 15.0]
    runtime.reset()  # the first sample after a reset fills the window again
    assert steps(runtime, [-0.25]) == [-2.5]


def test_the_input_history_holds_the_clipped_inputs_and_reset_zeroes_it(tmp_path):
    runtime = OnnxController.load(
        handmade(tmp_path / "u.onnx", term="u", padding="rest", d_a=2, u_max=2.5)
    )
    assert runtime.d_a == 2 and runtime.d_y == 2
    assert steps(runtime, [0.0] * 7) == [1.0, 1.0, 2.0, 2.0, 2.5, 2.5, 2.5]
    runtime.reset()
    assert steps(runtime, [0.0] * 3) == [1.0, 1.0, 2.0]


@pytest.mark.parametrize(("y", "setpoint"), [(float("nan"), 1.0), (0.0, float("inf"))])
def test_non_finite_numbers_are_refused_and_change_nothing(tmp_path, y, setpoint):
    runtime = OnnxController.load(handmade(tmp_path / "y.onnx", term="y", padding="same", d_a=0))
    assert runtime.step(y=0.5, setpoint=1.0) == 5.0
    with pytest.raises(ValueError, match="finite"):
        runtime.step(y=y, setpoint=setpoint)
    assert steps(runtime, [1.0, 2.0]) == [5.0, 5.0]  # the window still starts at 0.5


# --- load errors ----------------------------------------------------------------------


def test_a_missing_file_or_an_unexported_run_names_the_export_command(tmp_path):
    for path in (tmp_path / "nope.onnx", tmp_path):
        with pytest.raises(FileNotFoundError, match=r"python -m procrl\.export run="):
            OnnxController.load(path)


def test_a_file_that_is_not_onnx_is_a_value_error(tmp_path):
    (tmp_path / "bad.onnx").write_bytes(b"not a protobuf at all")
    with pytest.raises(ValueError, match="not a readable ONNX model"):
        OnnxController.load(tmp_path / "bad.onnx")
    good = handmade(tmp_path / "good.onnx", term="y", padding="rest", d_a=0)
    (tmp_path / "cut.onnx").write_bytes(good.read_bytes()[:100])
    with pytest.raises(ValueError, match="not a readable ONNX model"):
        OnnxController.load(tmp_path / "cut.onnx")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"procrl.format": "someone.else"}, "not a procrl controller"),
        ({"procrl.format_version": "5"}, "format version 5"),
        ({"procrl.window_padding": "mirror"}, "window_padding='mirror'"),
        ({"procrl.dims": "{"}, "broken procrl metadata"),
        ({"procrl.dims": json.dumps({"window": 4, "d_a": 0, "u_min": 0, "u_max": 1})}, "graph"),
    ],
)
def test_foreign_or_inconsistent_metadata_is_a_value_error(tmp_path, change, message):
    model = onnx.load(handmade(tmp_path / "x.onnx", term="y", padding="rest", d_a=0))
    props = {p.key: p.value for p in model.metadata_props}
    del model.metadata_props[:]
    helper.set_model_props(model, {**props, **change})
    onnx.save(model, tmp_path / "x.onnx")
    with pytest.raises(ValueError, match=message):
        OnnxController.load(tmp_path / "x.onnx")


# --- torch stays out ------------------------------------------------------------------


def run_python(code: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=cwd
    )


def test_the_runtime_runs_a_controller_where_torch_and_procrl_cannot_be_imported(fresh, tmp_path):
    """procrl_runtime with torch, TorchRL, tensordict and procrl refused (a target that
    has the runtime alone) steps the export as torch steps the controller."""
    from test_runtime import BLOCKED

    run = fresh["velocity-lstm"]
    code = (
        BLOCKED
        + f"""
import json
from procrl_runtime import OnnxController
ctrl = OnnxController.load({str(run)!r})
ctrl.reset()
print(json.dumps([ctrl.step(y=0.1 * k, setpoint=3.0) for k in range(5)]))
assert not any(m.split(".")[0] in ("torch", "procrl") for m in sys.modules)
"""
    )
    result = run_python(code, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    expected = Controller.load(run)
    expected.reset()
    torch_u = [expected.step(y=0.1 * k, setpoint=3.0) for k in range(5)]
    assert np.abs(np.array(json.loads(result.stdout)) - torch_u).max() < TOLERANCE


def test_importing_procrl_runtime_does_not_import_torch():
    result = run_python("import procrl.runtime, sys; assert 'torch' not in sys.modules")
    assert result.returncode == 0, result.stderr


# --- the command line -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([], "run=<run dir> is required"),
        (["run=/no/such/run"], "run='/no/such/run' is not a directory"),
        (["run=RUN", "outt=x.onnx"], "'outt' is not a key of the config; did you mean 'out'?"),
        (["run=RUN", "controller=missing.pt"], "controller='missing.pt': no controller file"),
        (["run=RUN", "controller=junk.pt"], "not a readable procrl controller file"),
        (["run=RUN", "out=RUN"], "is a directory: give a file"),
        (["run=RUN", "out=RUN/junk.pt/c.onnx"], "cannot be written"),
    ],
)
def test_bad_arguments_exit_2_with_one_line_naming_them(
    tmp_path, capsys, monkeypatch, args, message
):
    fresh_run(tmp_path, *FRESH["velocity-lstm"])
    (tmp_path / "junk.pt").write_bytes(b"junk")
    args = [a.replace("RUN", str(tmp_path)) for a in args]
    monkeypatch.setattr(sys, "argv", ["procrl.export", *args])
    with pytest.raises(SystemExit) as stopped:
        cli()
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("procrl.export: ") and err.count("\n") == 1, err
    assert message in err
    assert not list(tmp_path.glob("*.onnx"))


@pytest.mark.slow
def test_the_command_exports_a_trained_run(paper_run, tmp_path):
    """``python -m procrl.export run=<run dir>`` as a shell runs it, on a copy of the
    session's smoke run: one line naming the file, which loads and steps as the torch
    controller. (Its refusals, exit 2 and one line: the test above, through the same
    entry point.)"""
    run = copy_of(paper_run, tmp_path)
    (run / ONNX_FILE).unlink()
    result = subprocess.run(
        [sys.executable, "-m", "procrl.export", f"run={run}"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"written: {run / ONNX_FILE}")
    assert "Traceback" not in result.stderr
    assert closed_loop(Controller.load(run), OnnxController.load(run)) < TOLERANCE


# --- trained runs -----------------------------------------------------------------------

# the session's smoke runs (conftest) and the padding their actors have; other networks
# and windows: FRESH above
TRAINED = {
    "default": ("paper_run", "same"),  # the paper's actor inside the internal model (in process)
    "velocity-pi": ("smoke_pi_run", "rest"),  # the velocity actor from the tuned PI
}


@pytest.fixture(params=sorted(TRAINED))
def trained(request) -> tuple[Path, str]:
    """A smoke training run, exported with the command line."""
    fixture, padding = TRAINED[request.param]
    return request.getfixturevalue(fixture), padding


@pytest.mark.slow
def test_trained_controllers_agree_with_torch_on_the_public_test(trained):
    run, padding = trained
    ctrl, runtime = Controller.load(run), OnnxController.load(run)
    assert runtime.window_padding == ctrl.spec.window_padding == padding
    assert (runtime.d_y, runtime.d_a) == (ctrl.d_y, ctrl.d_a)
    assert (runtime.u_min, runtime.u_max) == (ctrl.dims.u_min, ctrl.dims.u_max)
    worst = closed_loop(ctrl, runtime)
    print(f"{run.name}: max |u_onnx - u_torch| = {worst:.3g}")
    assert worst < TOLERANCE
