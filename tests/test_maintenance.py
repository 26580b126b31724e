"""Keeping the model true: the loop's own log re-identified (``procrl.identify
data=<serve samples.csv>``), the deployed controller fine-tuned from it, a new controller
handed over to a running loop.

The loop's logs here are written by :func:`procrl.deploy.simulation.simulate_serve` (the
supervisor, the drift monitor and ``samples.csv`` of ``procrl.serve``, the plant a
transfer function); test_serve runs the OPC UA loop itself.
"""

from __future__ import annotations

import csv
import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import run_main
from procrl.deploy.simulation import Disturbances, operator_setpoints, simulate_serve
from procrl.identification.command import cli
from procrl.identification.serve_log import GOOD_EVENTS, is_serve_log
from procrl.plant.spec import PlantSpec
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl_runtime import ONNX_FILE, OnnxController
from procrl_runtime.handover import Handover, mismatch
from procrl_runtime.supervisor import Reading, Supervisor

PAPER = PlantSpec(num=[0.05], den=[1.0, -0.86, 0.0, 0.0], dt=1.0, u_min=-10.0, u_max=30.0)
NOISE = 0.05  # 1 % of the set-points' span


def loop_log(paper_run: Path, folder: Path, plant: PlantSpec, samples: int = 1500, **kw) -> Path:
    """The deployed smoke controller's loop on ``plant``, its serve folder naming it."""
    controller = OnnxController.load(paper_run)
    setpoint = operator_setpoints(samples, 0, 5, np.random.default_rng(0))
    disturbances = Disturbances(noise_std=NOISE, **kw)
    return simulate_serve(
        controller, plant, setpoint, folder, disturbances=disturbances, run=paper_run / ONNX_FILE
    )


def identify(tmp_path, monkeypatch, capsys, *args) -> tuple[int, str, Path]:
    """``procrl.identify`` in process: its exit code, what it printed, its folder."""
    out = tmp_path / "identified"
    capsys.readouterr()  # what the loop logged before: not the command's
    code, output = run_main(cli, [*args, f"out={out}"], monkeypatch, capsys)
    return code, output, out


def printed_command(output: str) -> list[str]:
    """The training command identify prints (its last line on stdout)."""
    lines = [line for line in output.splitlines() if line.startswith("python -m procrl.train")]
    assert len(lines) == 1, output
    return shlex.split(lines[0])


def test_identify_reads_a_serve_log_with_hold_rows_and_a_resumed_segment(
    paper_run, tmp_path, monkeypatch, capsys
) -> None:
    """The loop on the paper plant with its gain × 0.8: a read timeout (held input) and
    ticks the loop missed split the log; identify finds the deployed run from the serve
    folder, keeps its limits, set-points and operating point, and finds the drifted
    gain within 5 % and the dead time's whole samples; it prints the fine-tune."""
    drifted = PAPER.perturbed(gain=0.8)
    faults = {400: "read_timeout", 401: "read_timeout", 402: "read_timeout"}
    log = loop_log(paper_run, tmp_path / "serve", drifted, faults=faults, skipped={900: 4})
    rows = list(csv.DictReader(log.open()))
    assert [r["source"] for r in rows[400:403]] == ["hold"] * 3
    assert "resumed" in rows[403]["status"]  # control resumed after the held rows
    assert float(rows[900]["elapsed_s"]) - float(rows[899]["elapsed_s"]) == 5.0
    assert is_serve_log(log)
    code, output, out = identify(tmp_path, monkeypatch, capsys, f"data={log}")
    assert code == 0, output
    report = json.loads((out / "identification.json").read_text())
    assert report["data"]["segments"] == 3  # split at the held rows and at the missed ticks
    assert report["data"]["samples"] == 1500 - 3
    assert "3 rows of the loop not acting on a trusted reading" in output
    gain = report["parameters"]["gain"] / drifted.steady_state_gain
    assert abs(gain - 1) < 0.05, report["parameters"]
    assert abs(report["parameters"]["dead_time"] - 2.0) < 0.5  # z^-3: two whole samples
    assert report["deployed"] == str(paper_run)
    assert report["u_limits"] == [-10.0, 30.0]  # the deployed controller's, not given
    setpoints = yaml.safe_load((out / "plant_setpoints" / "identified.yaml").read_text())
    assert (setpoints["low"], setpoints["high"], setpoints["integer"]) == (0.0, 5.0, True)
    plant = yaml.safe_load((out / "plant" / "identified.yaml").read_text())
    assert plant["operating_point"]["u"] == 0.0 and plant["operating_point"]["y"] == 0.0
    assert (plant["u_min"], plant["u_max"]) == (-10.0, 30.0)
    words = printed_command(output)
    assert f"init={paper_run}" in words and "experiment=fine_tune" in words


def test_a_log_with_too_few_setpoint_changes_is_refused_in_one_line(
    paper_run, tmp_path, monkeypatch, capsys
) -> None:
    """Two hundred samples at one set-point after the first: nothing to identify from."""
    controller = OnnxController.load(paper_run)
    setpoint = np.r_[np.zeros(50), np.full(250, 3.0)]
    log = simulate_serve(
        controller, PAPER, setpoint, tmp_path / "serve", disturbances=Disturbances(NOISE)
    )
    code, output, out = identify(
        tmp_path, monkeypatch, capsys, f"data={log}", "init=" + str(paper_run)
    )
    assert code == 2
    lines = output.strip().splitlines()
    assert len(lines) == 1 and "did not move enough to identify" in lines[0]
    assert "1 set-point change" in lines[0] and not out.exists()


def test_a_serve_log_without_its_run_needs_the_limits_and_keeps_its_own_units(
    paper_run, tmp_path, monkeypatch, capsys
) -> None:
    """Without a serve folder naming the controller and without init=: the actuator's
    limits are required, and the record is in the loop's seconds; with init= the run's."""
    log = loop_log(paper_run, tmp_path / "serve", PAPER, samples=800)
    shutil.rmtree(tmp_path / "serve" / ".hydra")
    code, output, _ = identify(tmp_path, monkeypatch, capsys, f"data={log}")
    assert code == 2 and "u_min= is required" in output
    code, output, out = identify(
        tmp_path, monkeypatch, capsys, f"data={log}", "u_min=-10", "u_max=30"
    )
    assert code == 0, output
    assert json.loads((out / "identification.json").read_text())["deployed"] is None
    assert not any(word.startswith("init=") for word in printed_command(output))
    code, output, _ = identify(
        tmp_path, monkeypatch, capsys, f"data={log}", f"init={paper_run}", "u_max=20"
    )
    assert code == 2 and "differ from the deployed controller's -10 … 30" in output


def test_a_log_of_several_loops_and_a_folder_without_a_run_are_refused(
    paper_run, tmp_path, monkeypatch, capsys
) -> None:
    header = "time_utc,elapsed_s,sample,y.xD,y.xB,u_before.R,u.R,written,source,status"
    several = tmp_path / "column.csv"
    several.write_text(header + "\n" + "2026-01-01T00:00:00,0.0,0,1,1,0,0,1,rl,ok\n")
    code, output, _ = identify(
        tmp_path, monkeypatch, capsys, f"data={several}", "u_min=0", "u_max=1"
    )
    assert code == 2 and "several loops" in output and "y.xD" in output
    cut = tmp_path / "cut.csv"
    cut.write_text("time_utc,elapsed_s,sample,written,source,status\n2026-01-01,0.0,0,1,rl,ok\n")
    code, output, _ = identify(tmp_path, monkeypatch, capsys, f"data={cut}", "u_min=0", "u_max=1")
    assert code == 2 and "without its column(s) y, u, u_before, setpoint" in output
    log = loop_log(paper_run, tmp_path / "serve", PAPER, samples=600)
    code, output, _ = identify(tmp_path, monkeypatch, capsys, f"data={log}", f"init={tmp_path}")
    assert code == 2 and "holds no trained run" in output


def test_the_good_events_are_the_supervisors_non_faults() -> None:
    """identify reads as good exactly the events the loop counts as no fault (and ok,
    the set-point clipped, the PI outside the trained range)."""
    from procrl_runtime.supervisor import NOT_FAULTS

    assert NOT_FAULTS <= GOOD_EVENTS
    assert {"ok", "setpoint_clipped", "y_outside_training"} == GOOD_EVENTS - NOT_FAULTS


def test_a_carried_gain_makes_the_loop_on_a_scaled_plant_the_trained_loop(paper_run) -> None:
    """``Dims.u_gain = c`` on a plant of c times the gain (its internal model too): the
    outputs are the trained loop's on the trained plant, the inputs those over c."""
    from dataclasses import replace

    from procrl import Controller

    trained = Controller.load(paper_run)
    scaled = PAPER.perturbed(gain=0.8)
    carried = replace(trained.dims, u_gain=0.8)
    actor = trained.spec.make_actor(carried)
    actor.load_state_dict(trained.actor.state_dict())
    loops = {}
    for name, plant, ctrl in (
        (
            "trained",
            PAPER,
            Controller(
                trained.actor,
                trained.spec,
                trained.dims,
                model=make_internal_model(PAPER, StructureSpec()),
            ),
        ),
        (
            "carried",
            scaled,
            Controller(
                actor, trained.spec, carried, model=make_internal_model(scaled, StructureSpec())
            ),
        ),
    ):
        truth, ys, us = make_internal_model(plant, StructureSpec()), [], []
        for k in range(150):
            ys.append(truth.y_model)
            us.append(ctrl.step(y=truth.y_model, setpoint=2.0 if k < 80 else 1.0))
            truth.hold(us[-1])
        loops[name] = (np.array(ys), np.array(us))
    (y0, u0), (y1, u1) = loops["trained"], loops["carried"]
    assert np.ptp(y0) > 1.0  # the loop moves
    assert np.max(np.abs(y1 - y0)) < 1e-4
    assert np.max(np.abs(u1 - u0 / 0.8)) < 1e-4


# --- the hand-over ------------------------------------------------------------------------


def test_a_new_controller_takes_over_from_the_input_the_plant_holds(
    paper_run, smoke_pi_run
) -> None:
    """Mid-loop, the velocity actor (the tuned PI's moves) replaces the internal-model
    controller: its first input is within one PI step of the input the plant holds (the
    tuned PI's whole action on that sample's error, ``(kp + ki) |e|``: what a PI that
    takes over with a proportional kick would move)."""
    running, new = OnnxController.load(paper_run), OnnxController.load(smoke_pi_run)
    assert mismatch(running, new) is None
    supervisor = Supervisor(running, y_range=(-5.0, 10.0), setpoint_range=(0.0, 5.0), u_start=0.0)
    truth = make_internal_model(PAPER, StructureSpec())  # the plant, by its state space
    u, history = 0.0, []
    for k in range(160):
        if k == 120:  # on its way to 3, not at rest
            supervisor.replace(new, new.tuned_pi())
        decision = supervisor.decide(Reading(y=truth.y_model, setpoint=3.0, u=u))
        supervisor.applied(True)
        history.append((truth.y_model, decision.u, u, decision.events))
        u = decision.u
        truth.hold(u)
    y, u_new, u_plant, events = history[120]
    assert "resumed" in events
    kp, ki = new.pi_gains
    pi_step = (abs(kp) + abs(ki)) * abs(3.0 - y)
    assert abs(u_new - u_plant) <= pi_step, (u_new, u_plant, pi_step)
    assert abs(history[-1][0] - 3.0) < 0.05  # the new controller settles the loop


def test_a_controller_of_another_loop_is_refused_naming_what_differs(paper_run) -> None:
    """The checks of a hand-over: another input range, operating point or set-point range
    than the running controller's is named; the same controller passes."""
    from types import SimpleNamespace

    from procrl_runtime import OperatingPoint

    running = OnnxController.load(paper_run)
    same = {k: getattr(running, k) for k in ("signals", "u_min", "u_max", "setpoint_range")}
    same["operating_point"] = running.operating_point
    assert mismatch(running, SimpleNamespace(**same)) is None
    for change, named in (
        ({"u_max": running.u_max + 5.0}, "u_max"),
        ({"operating_point": OperatingPoint(u=40.0, y=50.0)}, "operating point"),
        ({"setpoint_range": (0.0, 10.0)}, "trained for set-points"),
    ):
        reason = mismatch(running, SimpleNamespace(**(same | change)))
        assert reason is not None and named in reason, (change, reason)


def test_a_file_that_fails_its_checks_is_refused(paper_run, tmp_path) -> None:
    deployed = tmp_path / "deployed.onnx"
    shutil.copy(paper_run / ONNX_FILE, deployed)
    running = OnnxController.load(deployed)
    handover = Handover(deployed, watch=True)
    assert not handover.due()  # nothing changed yet
    deployed.write_bytes(deployed.read_bytes()[:300])  # a copy cut short
    assert handover.due()
    refused = handover.load(running)
    assert isinstance(refused, str) and "does not load" in refused
    deployed.write_bytes(b"not a model")
    handover.request()
    assert handover.due() and isinstance(handover.load(running), str)
    shutil.copy(paper_run / ONNX_FILE, deployed)
    assert handover.due() and isinstance(handover.load(running), OnnxController)


# --- the fine-tune --------------------------------------------------------------------------


@pytest.mark.slow
def test_the_printed_fine_tune_starts_from_the_deployed_weights(
    paper_run, tmp_path, monkeypatch, capsys
) -> None:
    """identify's printed command, as the shell runs it from another folder (debug=smoke,
    its comparison on): the fine-tune loads the deployed networks (its actor moves little
    from them), its internal model is the re-identified one, and its comparison holds
    the deployed controller and the PIs."""
    import torch

    from procrl import Controller
    from procrl.reports.comparison import DEPLOYED

    drifted = PAPER.perturbed(gain=0.8)
    log = loop_log(paper_run, tmp_path / "serve", drifted)
    code, output, out = identify(tmp_path, monkeypatch, capsys, f"data={log}")
    assert code == 0, output
    elsewhere, run_dir = tmp_path / "elsewhere", tmp_path / "fine_tune"
    elsewhere.mkdir()
    words = printed_command(output)
    extra = ["debug=smoke", "train.baselines=true", f"hydra.run.dir={run_dir}"]
    done = subprocess.run(
        [sys.executable, *words[1:], *extra],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    deployed, tuned = Controller.load(paper_run), Controller.load(run_dir)
    before = torch.cat([p.detach().flatten() for p in deployed.actor.parameters()])
    after = torch.cat([p.detach().flatten() for p in tuned.actor.parameters()])
    torch.manual_seed(1)
    fresh = deployed.spec.make_actor(deployed.dims).parameters()
    fresh = torch.cat([p.detach().flatten() for p in fresh])
    assert float((fresh - before).norm() / before.norm()) > 1.0  # what a fresh start is
    assert float((after - before).norm() / before.norm()) < 0.3
    written = yaml.safe_load((out / "plant" / "identified.yaml").read_text())
    assert tuned.model.as_dict() != deployed.model.as_dict()  # the re-identified model
    assert abs(tuned.dims.u_gain - 0.8) < 0.04  # the gain carried over (0.8 × 5 %)
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert config["plant"]["num"] == written["num"] and config["init"] == str(paper_run)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert DEPLOYED in metrics["comparison"]["mean"]
    assert {"PI (tuned)", "PI (SIMC)"} <= set(metrics["comparison"]["mean"])
