"""Engineering units: a plant with an operating point trains in deviations and speaks
its own units at every interface (the controller file and ``Controller``, the ONNX file
and ``OnnxController``, ``serve`` against ``plant_server``); reverse-acting PIs; the
plant file by its path."""

from __future__ import annotations

import copy
import csv
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import run_main
from procrl import Controller
from procrl.plant.setpoints import PiecewiseConstantSetpoints
from procrl.plant.spec import PlantSpec
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl.rl.networks import Dims, NetworkSpec
from procrl_runtime import OperatingPoint, PIController

DIMS = Dims(window=3, n_features=2, d_a=2, n_u=1, u_min=-40.0, u_max=60.0, y_scale=5.0)
SPEC = NetworkSpec(hidden_size=8, actor="absolute")
POINT = OperatingPoint(u=40.0, y=60.3, u_name="FIC101.OP", y_name="FIC101.PV", u_unit="%")
# the evaluations' baselines that take no seconds of tuning or cone programs
FAST_BASELINES = ("baselines.optimum=false", "baselines.pi=false")
# the process the offset record comes from: 0.8 e^{-3 s} / (15 s + 1), around OP 40 %
TRUE = dict(num=[0.8], den=[15.0, 1.0], dt=None, sample_time=1.0, delay=3)


def _pair() -> tuple[Controller, Controller]:
    """The same weights and internal model, in the plant's units and in deviations."""
    torch.manual_seed(0)
    plant = PlantSpec(num=[0.05], den=[1.0, -0.94], dt=1.0, u_min=-40.0, u_max=60.0)
    model = make_internal_model(plant, StructureSpec())
    actor = SPEC.make_actor(DIMS)
    plant_units = Controller(actor, SPEC, DIMS, model=copy.deepcopy(model), operating_point=POINT)
    deviations = Controller(copy.deepcopy(actor), SPEC, DIMS, model=copy.deepcopy(model))
    return plant_units, deviations


def test_a_controller_with_an_operating_point_writes_the_deviation_inputs_plus_its_op():
    plant_units, deviations = _pair()
    assert (plant_units.u_min, plant_units.u_max) == (0.0, 100.0)
    assert (deviations.u_min, deviations.u_max) == (-40.0, 60.0)
    for y in (60.3, 60.8, 61.9, 62.4, 61.7):
        u = plant_units.step(y=y, setpoint=62.0)
        u_dev = deviations.step(y=y - POINT.y, setpoint=62.0 - POINT.y)
        assert abs(u - (u_dev + POINT.u)) < 1e-9
        assert 0.0 <= u <= 100.0


def test_the_controller_file_keeps_the_operating_point(tmp_path):
    plant_units, _ = _pair()
    plant_units.save(tmp_path / "c.pt")
    loaded = Controller.load(tmp_path / "c.pt")
    assert loaded.operating_point == POINT
    plant_units.reset()
    for y in (60.3, 61.0):
        assert loaded.step(y=y, setpoint=61.5) == plant_units.step(y=y, setpoint=61.5)
    content = torch.load(tmp_path / "c.pt", weights_only=True)
    content["operating_point"] = {**POINT.as_dict(), "offset": 1}
    torch.save(content, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match=r"operating point cannot be read.*offset"):
        Controller.load(tmp_path / "bad.pt")


def test_an_operating_point_refuses_what_is_not_a_number():
    with pytest.raises(ValueError, match=r"operating_point\.y must be finite"):
        OperatingPoint(u=1.0, y=float("nan"))
    with pytest.raises(ValueError, match=r"operating_point\.u must be a number"):
        OperatingPoint.from_dict({"u": "40 %", "y": 1.0})
    assert POINT.label("y") == "FIC101.PV" and POINT.label("u") == "FIC101.OP [%]"


def test_a_reverse_acting_pi_has_negative_gains_and_starts_at_the_op():
    pi = PIController(-2.0, -0.5, 0.0, 100.0, u_start=40.0)
    assert pi.step(y=60.0, setpoint=60.0) == 40.0  # at rest at the operating point
    assert pi.step(y=60.0, setpoint=61.0) < 40.0  # more output wants less input
    with pytest.raises(ValueError, match="opposite signs"):
        PIController(2.0, -0.5, 0.0, 100.0)


def test_set_points_in_the_plants_units_draw_its_integers_in_deviations():
    schedule = PiecewiseConstantSetpoints(58.0, 63.0, integer=True).relative_to(60.3)
    assert (schedule.low, schedule.high) == pytest.approx((-2.3, 2.7))
    draws = schedule.sample(torch.Size([400]), 1, 1, torch.Generator().manual_seed(0))
    values = set(np.round(draws.numpy().ravel() + 60.3, 6).tolist())
    assert values == {58.0, 59.0, 60.0, 61.0, 62.0, 63.0}


def test_a_plant_file_path_is_respelt_as_hydra_takes_it(tmp_path):
    from procrl.cli import PlantFileError, plant_file_arguments

    out = tmp_path / "out (1)"
    for folder, name in (("plant", "identified"), ("plant_setpoints", "identified")):
        (out / folder).mkdir(parents=True)
        (out / folder / f"{name}.yaml").write_text(f"# {folder}\n")
    option = out / "plant" / "identified.yaml"
    args = plant_file_arguments([f"plant={option}", "seed=1", "--cfg", "job"])
    assert args == [
        f"hydra.searchpath=['file://{out}']",
        "plant=identified",
        "seed=1",
        "--cfg",
        "job",
    ]
    # a file outside a plant/ folder, or named as one of procrl's plants: copied apart,
    # the files beside it too, its folder searched first
    for loose, name in (
        (tmp_path / "my_plant.yaml", "my_plant"),
        (out / "plant" / "paper.yaml", "paper_file"),
    ):
        loose.write_text("num: [1]\n")
        args = plant_file_arguments([f"plant={loose}", "hydra.searchpath=[pkg://x]"])
        root = Path(args[1].removeprefix("hydra.searchpath=['file://").partition("'")[0])
        assert args[0] == f"plant={name}" and args[1].endswith(",pkg://x]")
        assert (root / "plant" / f"{name}.yaml").read_text() == "num: [1]\n"
    # a sweep over two identified plants: each its own name and set-points
    other = tmp_path / "other" / "plant" / "identified.yaml"
    other.parent.mkdir(parents=True)
    other.write_text("num: [2]\n")
    args = plant_file_arguments([f"plant={option},{other}"])
    assert args[1] == "plant=identified_0,identified_1"
    roots = [Path(r.strip("'").removeprefix("file://")) for r in args[0][18:-1].split(",")]
    assert (roots[0] / "plant_setpoints" / "identified_0.yaml").read_text() == "# plant_setpoints\n"
    assert (roots[1] / "plant" / "identified_1.yaml").read_text() == "num: [2]\n"
    with pytest.raises(PlantFileError, match="no such file"):
        plant_file_arguments([f"plant={tmp_path / 'none.yaml'}"])
    # structure settings written for structure=internal_model alone (before 0.16.0): the
    # keys beyond it name no schema, and structure=internal_model_full has none
    (out / "plant_structure").mkdir()
    old = out / "plant_structure" / "identified_internal_model.yaml"
    old.write_text("# @package structure\ntrim_band: 0.02\ntraining_mismatch_filter: 0.0\n")
    with pytest.raises(PlantFileError, match=r"run procrl\.identify again"):
        plant_file_arguments([f"plant={option}"], structure=True)
    assert plant_file_arguments([f"plant={option}"])[1] == "plant=identified"  # no structure
    old.with_name("identified_internal_model_full.yaml").write_text("# structure\n")
    assert plant_file_arguments([f"plant={option}"], structure=True)[1] == "plant=identified"


def test_plant_identified_alone_names_the_path_to_give(monkeypatch, capsys, tmp_path):
    from procrl.train import cli

    code, out = run_main(
        cli, ["plant=identified", "debug=smoke"], monkeypatch, capsys, cwd=tmp_path
    )
    assert code == 2 and len(out.strip().splitlines()) == 1
    assert "give its path, plant=<identify's out>/plant/identified.yaml" in out


# --- end to end: an offset record, identified, trained, driven in the plant's units -------


def offset_record(path: Path, samples: int = 900, seed: int = 1) -> Path:
    """A historian export of the true process around OP 40 %, PV 60.3 (limits 0–100 %)."""
    from procrl.identification.example import simulate

    rng = np.random.default_rng(seed)
    plant = PlantSpec(**TRUE, u_min=-40.0, u_max=60.0)
    u = np.repeat(rng.uniform(30.0, 55.0, size=-(-samples // 45)), 45)[:samples]
    u[:45] = 40.0
    y = 60.3 + simulate(plant, u - 40.0) + rng.normal(0.0, 0.03, samples)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["Timestamp", "FIC101.OP", "FIC101.PV"])
        for k in range(samples):
            stamp = np.datetime64("2026-12-01T08:00:00") + np.timedelta64(k, "s")
            writer.writerow([str(stamp).replace("T", " "), f"{u[k]:.4f}", f"{y[k]:.4f}"])
    return path


@pytest.fixture(scope="module")
def offset_run(tmp_path_factory) -> Path:
    """The offset record identified as exported, its printed command trained with
    ``debug=smoke`` and exported, in subprocesses as a user runs them."""
    folder = tmp_path_factory.mktemp("offset")
    data = offset_record(folder / "historian.csv")
    identified = subprocess.run(
        [
            sys.executable,
            "-m",
            "procrl.identify",
            f"data={data}",
            "time=Timestamp",
            "u=FIC101.OP",
            "y=FIC101.PV",
            "u_min=0",
            "u_max=100",
            f"out={folder / 'model'}",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    command = identified.stdout.strip().splitlines()[-1].split()
    assert command[:3] == ["python", "-m", "procrl.train"] and command[3].startswith("plant=/")
    run = folder / "run"
    subprocess.run(
        [sys.executable, *command[1:], "debug=smoke", f"hydra.run.dir={run}", "seed=0"],
        capture_output=True,
        text=True,
        check=True,
        cwd="/",  # the printed command works from any folder
    )
    subprocess.run(
        [sys.executable, "-m", "procrl.export", f"run={run}"], check=True, capture_output=True
    )
    return run


@pytest.mark.slow
def test_the_offset_record_trains_a_controller_that_speaks_its_units(offset_run):
    """The identified plant file holds the operating point and the tags; the controller
    file, ``Controller`` and ``OnnxController`` take the PV and return the OP."""
    from procrl_runtime import OnnxController

    torch_ctrl, onnx_ctrl = Controller.load(offset_run), OnnxController.load(offset_run)
    point = torch_ctrl.operating_point
    assert point.u == 40.0 and abs(point.y - 60.3) < 0.05
    assert (point.u_name, point.y_name, point.time_unit) == ("FIC101.OP", "FIC101.PV", "s")
    assert onnx_ctrl.operating_point == point
    assert (
        (torch_ctrl.u_min, torch_ctrl.u_max) == (0.0, 100.0) == (onnx_ctrl.u_min, onnx_ctrl.u_max)
    )
    low, high = onnx_ctrl.setpoint_range
    assert 48.0 < low < 56.0 and 68.0 < high < 76.0  # the PV range in the record, widened
    deviations = copy.deepcopy(torch_ctrl)
    deviations.operating_point, deviations._point = None, OperatingPoint()
    for y in np.linspace(60.3, 63.0, 12):
        u = torch_ctrl.step(y=float(y), setpoint=62.0)
        u_dev = deviations.step(y=float(y) - point.y, setpoint=62.0 - point.y)
        assert abs(u - (u_dev + point.u)) < 1e-9
        assert abs(onnx_ctrl.step(y=float(y), setpoint=62.0) - u) < 1e-4
    # taking over a loop that holds 40 % (serve's bumpless start): 40 % is the first write
    onnx_ctrl.reset()
    onnx_ctrl.resume(y=60.5, setpoint=61.0, u=40.0)
    assert onnx_ctrl.tracks and onnx_ctrl.step(y=60.5, setpoint=61.0) == 40.0
    onnx_ctrl.resume(y=60.5, setpoint=61.0, u=40.0)
    onnx_ctrl.hold(55.0)  # a sample held over before the first step: that input is the one
    assert onnx_ctrl.step(y=60.5, setpoint=61.0) == 55.0


@pytest.mark.slow
def test_evaluate_tables_and_figures_of_a_controller_in_plant_units(offset_run, tmp_path):
    """The comparison's figure is drawn in the plant's units; the report names them."""
    import json

    run = Path(shutil.copytree(offset_run, tmp_path / "run"))
    result = subprocess.run(
        [sys.executable, "-m", "procrl.evaluate", f"run={run}", *FAST_BASELINES],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    (report_file,) = run.glob("evaluation/test-*/metrics.json")
    report = json.loads(report_file.read_text())
    assert report["operating_point"]["y_name"] == "FIC101.PV"
    setpoints = report["protocol"]["setpoints"]
    assert all(-10.0 < (v[0] if isinstance(v, list) else v) < 15.0 for v in setpoints)
    grid = ["protocol=robustness", "protocol.gains=[1.0]", "protocol.time_constants=[1.0]"]
    grid += ["protocol.delays=[0]", *FAST_BASELINES]
    result = subprocess.run(
        [sys.executable, "-m", "procrl.evaluate", f"run={run}", *grid],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    assert "the steps at set-point" in result.stderr  # 3.0 lies outside 52 … 72: the middle
    (grid_file,) = run.glob("evaluation/robustness-*/robustness.json")
    robustness = json.loads(grid_file.read_text())
    assert robustness["operating_point"]["u"] == 40.0
    point = robustness["operating_point"]
    step_setpoint = robustness["grid"]["step_setpoint"] + point["y"]  # kept in deviations
    assert 52.0 < step_setpoint < 72.0  # inside the trained range, in the plant's units
    # another plant's operating point would bias every sample: refused in one line
    other = tmp_path / "other" / "plant" / "identified.yaml"
    other.parent.mkdir(parents=True)
    text = (offset_run.parent / "model" / "plant" / "identified.yaml").read_text()
    other.write_text(text.replace("u: 40.0", "u: 45.0"))
    result = subprocess.run(
        [sys.executable, "-m", "procrl.evaluate", f"run={run}", f"plant={other}"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert "is not the controller's" in result.stderr


@pytest.mark.slow
@pytest.mark.realtime
def test_serve_drives_the_identified_plant_server_in_its_units(offset_run, tmp_path):
    """``plant_server plant=<the identified file>`` serves the PV and takes the OP; serve
    resumes from the OP the plant holds (40 %), writes inside 0–100 %, and its log
    replays through ``OnnxController`` in the same units."""
    from test_serve import free_port, plant_server, replay, samples, serve

    plant_file = offset_run.parent / "model" / "plant" / "identified.yaml"
    port, log = free_port(), tmp_path / "log"
    settings = ("security=none", "wait_for_client=true", f"plant={plant_file}")
    with plant_server(port, *settings, setpoint=61.5):
        result = serve(offset_run, port, log, "security=none", "steps=60")
    assert result.returncode == 0, result.stderr
    rows = samples(log)
    first = next(row for row in rows if row["source"] == "rl")
    assert "resumed" in first["events"] and first["u_before"] == 40.0
    assert first["u"] == 40.0  # bumpless: the first write is the OP the plant holds
    assert abs(first["y"] - 60.3) < 0.05  # the plant at rest at its operating point
    assert all(0.0 <= row["u"] <= 100.0 for row in rows if row["u"] is not None)
    assert replay(rows, offset_run) <= 1e-6


@pytest.mark.slow
def test_a_reverse_acting_record_is_identified_trained_and_judged_with_its_sign(tmp_path):
    """A cooling valve (gain -0.6): identified with its sign, the printed command trains
    on it, and the run's PIs (tuned and SIMC) have negative gains."""
    import json

    from procrl.identification.example import simulate, write_csv

    rng = np.random.default_rng(4)
    plant = PlantSpec(num=[-0.6], den=[8.0, 1.0], dt=None, sample_time=1.0, delay=2)
    u = np.repeat(rng.uniform(20.0, 70.0, size=20), 40)
    u[:40] = 50.0
    y = 35.0 + simulate(plant, u - 50.0) + rng.normal(0.0, 0.05, u.size)
    data = write_csv(tmp_path / "cooling.csv", u, y)
    out = [f"out={tmp_path / 'model'}"]
    identified = subprocess.run(
        [sys.executable, "-m", "procrl.identify", f"data={data}", "u_min=0", "u_max=100", *out],
        capture_output=True,
        text=True,
    )
    assert identified.returncode == 0, identified.stderr
    report = json.loads((tmp_path / "model" / "identification.json").read_text())
    assert report["parameters"]["gain"] == pytest.approx(-0.6, rel=0.05)
    assert report["simc_pi"]["kp"] < 0 and report["simc_pi"]["ki"] < 0
    command = identified.stdout.strip().splitlines()[-1].split()
    run = tmp_path / "run"
    trained = subprocess.run(
        [
            sys.executable,
            *command[1:],
            "debug=smoke",
            "train.baselines=true",
            f"hydra.run.dir={run}",
        ],
        capture_output=True,
        text=True,
    )
    assert trained.returncode == 0, trained.stderr
    comparison = json.loads((run / "metrics.json").read_text())["comparison"]
    assert comparison["pi_gains"]["kp"] < 0 and comparison["pi_gains"]["ki"] < 0
    assert comparison["simc_gains"]["kp"] < 0 and comparison["simc_gains"]["ki"] < 0
    pi = comparison["mean"]["PI (tuned)"]
    assert pi["ss_err"] < 0.05  # the PI with its sign right settles on every set-point
