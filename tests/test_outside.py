"""``python -m procrl.evaluate controller=<spec>``: a controller from outside procrl (a
class by module or file, an exported ``.onnx``, a PI by its gains) judged on the same
protocols as a run, beside the tuned PI; a misbehaving one refused in one line."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from conftest import run_main
from procrl.baselines.pi import tune_pi
from procrl.baselines.reference import PI, RL
from procrl.files import CONF_DIR
from procrl.plant.build import make_plant
from procrl.plant.protocol import TUNING_SETPOINTS
from procrl.reports.evaluate import evaluate
from procrl.reports.evaluate_outside import OutsideEvaluationError, evaluation_dir
from procrl.reports.outside import OutsideControllerError, outside_controller

FAST = ("baselines.optimum=false", "baselines.simc=false")
SMALL_GRID = (  # two drifted cells and the two steps: every part of the grid, in seconds
    "protocol=robustness",
    "protocol.gains=[0.8,1.2]",
    "protocol.time_constants=[1.0]",
    "protocol.delays=[0]",
)
# a velocity-form PI written as a user writes one, its gains filled in by the test
PI_CLASS = """
class SitePI:
    kp, ki, low, high = {kp!r}, {ki!r}, -10.0, 30.0

    def reset(self):
        self.u, self.e = 0.0, 0.0

    def step(self, y, setpoint):
        e = setpoint - y
        self.u = min(max(self.u + self.kp * (e - self.e) + self.ki * e, self.low), self.high)
        self.e = e
        return self.u
"""
MISBEHAVING = """
import numpy as np

class Raises:
    def reset(self):
        self.t = 0

    def step(self, y, setpoint):
        self.t += 1
        if self.t == 4:
            raise RuntimeError("sensor table empty")
        return 1.0

class Text(Raises):
    def step(self, y, setpoint):
        return "open"

class TwoInputs(Raises):
    def step(self, y, setpoint):
        return np.array([1.0, 2.0])

class NotFinite(Raises):
    def step(self, y, setpoint):
        return float("nan")

class NoStep:
    def reset(self):
        pass
"""


def judged(tmp_path: Path, spec: str, *overrides: str) -> dict:
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=[f"controller={spec}", *FAST, *overrides])
    return evaluate(cfg, tmp_path / "evaluation")


@pytest.fixture(scope="module")
def tuned():
    pi = tune_pi(make_plant_paper(), TUNING_SETPOINTS)
    return pi.kp, pi.ki


def make_plant_paper():
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return make_plant(compose("evaluate").plant)


@pytest.mark.slow
@pytest.mark.parametrize("protocol", [(), SMALL_GRID], ids=["test", "robustness"])
def test_a_pi_written_outside_with_the_tuned_gains_scores_as_the_tuned_pi(
    tuned, tmp_path, protocol
):
    (tmp_path / "site.py").write_text(PI_CLASS.format(kp=tuned[0], ki=tuned[1]))
    report = judged(tmp_path, f"{tmp_path / 'site.py'}:SitePI", *protocol)
    assert report["judged"] == "SitePI" and report["controller"]["kind"] == "class"
    if not protocol:
        mine, theirs = (report["controllers"][k]["episodes"] for k in ("SitePI", PI))
        for key in ("return", "iae", "tv"):
            np.testing.assert_allclose(mine[key], theirs[key], rtol=1e-9, atol=0)
        assert report["gap_to_pi_pct"]["SitePI"] == pytest.approx(0.0, abs=1e-9)
        assert (tmp_path / "evaluation" / "tracking.png").is_file()
        return
    assert len(report["cells"]) == 4  # two drifted plants, the output and the input step
    for cell in report["cells"]:
        mine, theirs = cell["controllers"]["SitePI"], cell["controllers"][PI]
        assert mine["return"] == pytest.approx(theirs["return"], rel=1e-9)
        assert cell["gap_to_pi_pct"] == pytest.approx(0.0, abs=1e-9)
    table = (tmp_path / "evaluation" / "robustness.md").read_text()
    assert "SitePI return" in table and "SitePI vs PI [%]" in table


@pytest.mark.slow
def test_a_pi_by_its_gains_and_a_class_by_module_score_alike(tuned, tmp_path, monkeypatch):
    (tmp_path / "site_module.py").write_text(PI_CLASS.format(kp=tuned[0], ki=tuned[1]))
    monkeypatch.syspath_prepend(str(tmp_path))
    by_module = judged(tmp_path / "a", "site_module:SitePI")
    by_gains = judged(tmp_path / "b", f'"pi:kp={tuned[0]!r},ki={tuned[1]!r}"')
    name = by_gains["judged"]
    assert name.startswith("PI (kp ") and by_gains["controller"]["kp"] == tuned[0]
    assert by_module["controllers"]["SitePI"]["episodes"]["return"] == pytest.approx(
        by_gains["controllers"][name]["episodes"]["return"], rel=1e-12
    )


@pytest.mark.slow
def test_an_exported_controller_scores_as_its_run(paper_run, tmp_path):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=[f"run={paper_run}", *FAST])
    own = evaluate(cfg, tmp_path / "run-evaluation", [f"run={paper_run}"])
    report = judged(tmp_path, str(paper_run / "controller.onnx"))
    name = report["judged"]
    assert name == f"{paper_run.name}/controller" and report["controller"]["kind"] == "onnx"
    exported, trained = (r["controllers"][k]["episodes"] for r, k in ((report, name), (own, RL)))
    # the same actor in onnxruntime's float32 kernels and torch's (their inputs differ by
    # up to 2e-6), each episode's figures float32 sums of 200 steps
    np.testing.assert_allclose(exported["return"], trained["return"], rtol=5e-6)
    np.testing.assert_allclose(exported["iae"], trained["iae"], rtol=5e-6)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("Raises", "episode 1, step 3: step(y=0.05, setpoint=1) raised RuntimeError: sensor table"),
        ("Text", "episode 1, step 0: step returned 'open', not a number"),
        ("TwoInputs", "episode 1, step 0: step returned 2 values (shape [2]); the plant has 1"),
        ("NotFinite", "episode 1, step 0: step returned nan, not a finite number"),
    ],
)
def test_a_misbehaving_controller_is_named_by_episode_and_step(tmp_path, name, message):
    (tmp_path / "bad.py").write_text(MISBEHAVING)
    with pytest.raises(OutsideEvaluationError, match=re.escape(message)):
        judged(
            tmp_path,
            f"{tmp_path / 'bad.py'}:{name}",
            "protocol.setpoints=[[1.0]]",
            "baselines.pi=false",
        )
    assert not (tmp_path / "evaluation" / "metrics.json").exists()


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("nowhere.py:X", "no such file nowhere.py"),
        ("json:NoSuchClass", "json has no class 'NoSuchClass'"),
        ("no_such_module_here:X", "importing no_such_module_here raised ModuleNotFoundError"),
        ("MyController", "give a class as <module>:<Class> or <file.py>:<Class>"),
        ("missing.onnx", "controller=missing.onnx: no such file"),
        ("pi:kp=0.5", "give both gains as numbers, e.g. pi:kp=0.5,ki=0.1"),
        ("pi:kp=0.5,ki=-0.1", "have opposite signs"),
    ],
)
def test_a_controller_that_cannot_be_built_is_refused_in_one_line(spec, message):
    with pytest.raises(OutsideControllerError, match=re.escape(message)):
        outside_controller(spec, make_plant_paper())


def test_a_class_without_step_is_refused(tmp_path):
    (tmp_path / "bad.py").write_text(MISBEHAVING)
    with pytest.raises(OutsideControllerError, match=r"NoStep has no step\(\)"):
        outside_controller(f"{tmp_path / 'bad.py'}:NoStep", make_plant_paper())


COLUMN_PIS = """
import numpy as np

class TwoPIs:
    kp, ki = np.array([0.2, -0.1]), np.array([0.05, -0.02])

    def reset(self):
        self.u, self.e = np.zeros(2), np.zeros(2)

    def step(self, y, setpoint):
        e = np.asarray(setpoint) - np.asarray(y)
        self.u = np.clip(self.u + self.kp * (e - self.e) + self.ki * e, -1, 1)
        self.e = e
        return self.u
"""


@pytest.mark.slow
def test_a_controller_of_the_column_is_judged_on_its_own_test_and_a_scalar_refused(tmp_path):
    (tmp_path / "column.py").write_text(COLUMN_PIS)
    (tmp_path / "bad.py").write_text(MISBEHAVING)
    report = judged(tmp_path, f"{tmp_path / 'column.py'}:TwoPIs", "plant=woodberry")
    episodes = report["controllers"]["TwoPIs"]["episodes"]["return"]
    assert len(episodes) == len(report["protocol"]["setpoints"]) and np.all(np.isfinite(episodes))
    assert PI in report["controllers"] and report["pi_gains"]["pairs"] == [[0, 0], [1, 1]]
    with pytest.raises(OutsideEvaluationError, match=re.escape("the plant has 2 input(s)")):
        judged(tmp_path / "b", f"{tmp_path / 'bad.py'}:Raises", "plant=woodberry")


def test_each_controller_has_a_folder_of_its_own():
    assert evaluation_dir("outputs/run", None) == "outputs/run/evaluation"
    assert evaluation_dir(None, "site.py:SitePI") == "outputs/evaluate/SitePI"
    assert evaluation_dir(None, "pi:kp=0.5,ki=0.1") == "outputs/evaluate/pi-kp_0.5_ki_0.1"
    assert evaluation_dir(None, "runs/a/controller.onnx") == "outputs/evaluate/controller"


@pytest.mark.slow
def test_the_command_judges_a_pi_by_its_gains_and_refuses_a_bad_one(tmp_path, monkeypatch, capsys):
    from procrl.evaluate import cli

    monkeypatch.chdir(tmp_path)
    code, output = run_main(cli, ["controller=pi:kp=0.5,ki=0.1", *FAST], monkeypatch, capsys)
    assert code == 0, output
    (metrics,) = (tmp_path / "outputs" / "evaluate").glob("pi-kp_0.5_ki_0.1/test-*/metrics.json")
    report = json.loads(metrics.read_text())
    assert report["controller"] == {
        "spec": "pi:kp=0.5,ki=0.1", "name": "PI (kp 0.5, ki 0.1)", "kind": "pi", "kp": 0.5,
        "ki": 0.1,
    }  # fmt: skip
    (tmp_path / "bad.py").write_text(MISBEHAVING)
    code, output = run_main(cli, ["controller=bad.py:Text", *FAST], monkeypatch, capsys)
    assert code == 2 and output.strip().splitlines()[-1].startswith("procrl.evaluate: controller=")
    assert not list((tmp_path / "outputs" / "evaluate").glob("Text/*"))
    assert "Traceback" not in output
    del sys.modules["procrl_outside_bad"]


@pytest.mark.slow
def test_the_report_ranks_a_run_and_outside_controllers_in_one_table(
    paper_run, tuned, tmp_path, capsys
):
    from procrl.reports.report import main as report_main

    (tmp_path / "site.py").write_text(PI_CLASS.format(kp=tuned[0], ki=tuned[1]))
    folders = {
        "site-test": (f"controller={tmp_path / 'site.py'}:SitePI",),
        "site-grid": (f"controller={tmp_path / 'site.py'}:SitePI", *SMALL_GRID),
        "onnx-test": (f"controller={paper_run / 'controller.onnx'}",),
        "run-test": (f"run={paper_run}",),
    }
    for name, overrides in folders.items():
        grid = any(o == "protocol=robustness" for o in overrides)
        fewer = () if grid else ("protocol.setpoints=[[1.0],[4.0]]",)
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose("evaluate", overrides=[*overrides, *FAST, *fewer])
        evaluate(cfg, tmp_path / "evaluations" / name, list(overrides))
        (tmp_path / "evaluations" / name / ".hydra").mkdir()  # as hydra leaves it
    report_main(["--rank", str(tmp_path / "evaluations")])
    table = (tmp_path / "evaluations" / "ranking.md").read_text()
    assert table == capsys.readouterr().out.split("\nwritten: ")[0].strip() + "\n"
    rows = {line.split(" | ")[1]: line.split(" | ") for line in table.splitlines()[4:]}
    run, onnx = f"procrl ({paper_run.name})", f"{paper_run.name}/controller"
    assert set(rows) == {"PI (tuned)", "SitePI", onnx, run}
    assert rows["SitePI"][2] == "class" and rows["SitePI"][6] == "0 of 4"  # equal, not ahead
    assert rows["SitePI"][3] == rows["PI (tuned)"][3]  # the same PI: the same test return
    assert rows[onnx][3] == rows[run][3] and rows[onnx][2] == "onnx"
    assert rows[run][-1].strip(" |") == str(paper_run)


PV_PI = """
class PVPI:
    def reset(self):
        self.u, self.e = 40.0, 0.0  # FIC101.OP [%] at the record's operating point

    def step(self, y, setpoint):
        assert 40.0 < y < 80.0 and 40.0 < setpoint < 80.0, (y, setpoint)  # FIC101.PV
        e = setpoint - y
        self.u = min(max(self.u + 1.0 * (e - self.e) + 0.2 * e, 0.0), 100.0)
        self.e = e
        return self.u
"""


@pytest.mark.slow
def test_on_an_identified_plant_the_controller_speaks_the_records_units(
    tmp_path, monkeypatch, capsys
):
    from test_units import offset_record

    from procrl.evaluate import cli

    data = offset_record(tmp_path / "historian.csv")
    subprocess.run(
        [sys.executable, "-m", "procrl.identify", f"data={data}", "time=Timestamp",
         "u=FIC101.OP", "y=FIC101.PV", "u_min=0", "u_max=100", f"out={tmp_path / 'model'}"],
        check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    (tmp_path / "pvpi.py").write_text(PV_PI)
    monkeypatch.chdir(tmp_path)
    plant = f"plant={tmp_path / 'model' / 'plant' / 'identified.yaml'}"
    code, output = run_main(cli, ["controller=pvpi.py:PVPI", plant, *FAST], monkeypatch, capsys)
    assert code == 0, output
    (metrics,) = (tmp_path / "outputs" / "evaluate").glob("PVPI/test-*/metrics.json")
    report = json.loads(metrics.read_text())
    assert report["operating_point"]["y_name"] == "FIC101.PV"
    assert np.all(np.isfinite(report["controllers"]["PVPI"]["episodes"]["return"]))
