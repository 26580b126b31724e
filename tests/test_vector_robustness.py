"""Drift of a plant with several loops (one channel at a time) and of an ODE plant (one
parameter of its right-hand side at a time), and ``procrl.evaluate protocol=robustness``
on them."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import control
import numpy as np
import pytest

from conftest import CSTR, WOOD_BERRY, run_main, vector_run
from procrl.plant.mimo import TransferMatrix
from procrl.plant.ode import ODESpec
from procrl.reports.robustness import RobustnessGrid, vector_cells


def test_a_drifted_channel_changes_alone_and_as_asked():
    column = TransferMatrix(**WOOD_BERRY)
    drifted = column.perturbed((1, 0), gain=1.25, time_constant=1.3, delay=1)
    gains, nominal = drifted.steady_state_gain, column.steady_state_gain
    np.testing.assert_allclose(gains[1, 0], 1.25 * nominal[1, 0], rtol=1e-9)
    mask = np.ones((2, 2), bool)
    mask[1, 0] = False
    np.testing.assert_array_equal(gains[mask], nominal[mask])
    # xB ← R is 6.6 e^{-7s} / (10.9 s + 1): its pole moves to e^{-1 / (1.3 · 10.9)}
    pole = drifted.channel(1, 0).poles()
    assert np.max(np.abs(pole)) == pytest.approx(math.exp(-1.0 / (1.3 * 10.9)), rel=1e-9)
    assert drifted.delay == ((1, 3), (8, 3))
    # the step response of the drifted channel: a continuous first-order lag of 14.17
    # min, sampled, one sample later than before
    t = np.arange(60.0)
    _, step = control.step_response(drifted.channel(1, 0), t)
    expected = np.where(t >= 9, 8.25 * (1 - np.exp(-(t - 8) / (1.3 * 10.9))), 0.0)
    np.testing.assert_allclose(np.ravel(step), expected, atol=1e-9)


def test_a_drift_that_cannot_be_built_is_named():
    column = TransferMatrix(**WOOD_BERRY)
    with pytest.raises(ValueError, match=r"cannot remove 2 sample\(s\) of dead time from channel"):
        column.perturbed((0, 0), delay=-2)
    with pytest.raises(ValueError, match=r"channel \(2, 0\) is not one of the 2×2"):
        column.perturbed((2, 0), gain=1.1)
    no_coupling = {**WOOD_BERRY, "num": [[[12.8], [0.0]], [[6.6], [-19.4]]]}
    with pytest.raises(ValueError, match=r"channel \(0, 1\) has no coupling"):
        TransferMatrix(**no_coupling).perturbed((0, 1), gain=1.1)


def test_a_drifted_reactor_has_its_parameter_changed_and_starts_where_it_ran():
    reactor = ODESpec(**CSTR)
    fouled = reactor.perturbed("ua", 0.9)
    assert fouled.parameters["ua"] == pytest.approx(0.9 * 5.0e4)
    assert fouled.parameters["k0"] == reactor.parameters["k0"]
    assert fouled.start == "given" and fouled.x_start == reactor.x_start
    # with less cooling, the start is no steady state any more: the reactor heats up
    assert fouled.derivative(fouled.x_start, fouled.u0)[1] > 0
    with pytest.raises(ValueError, match=r"protocol.parameters='uaa' is not a parameter"):
        reactor.perturbed("uaa", 0.9)


def test_the_column_drifts_every_channel_one_factor_at_a_time():
    cells = vector_cells(TransferMatrix(**WOOD_BERRY), RobustnessGrid())
    names = [name for name, _, _ in cells]
    assert names[0] == "nominal" and len(cells) == 1 + 4 * 6
    assert "y2 ← u1: dead time -1" in names
    # the reference's xD ← R channel has one sample of dead time: removing it works
    delays = {name: plant for name, _, plant in cells}
    assert delays["y1 ← u1: dead time -1"].delay[0][0] == 0
    grid = RobustnessGrid(parameters={"ua": [0.9, 1.0, 1.1]})
    reactor = vector_cells(ODESpec(**CSTR), grid)
    assert [name for name, _, _ in reactor] == ["nominal", "ua ×0.9", "ua ×1.1"]
    with pytest.raises(ValueError, match=r"name them, e.g. protocol.parameters=.* \(it has .*ua"):
        vector_cells(ODESpec(**CSTR), RobustnessGrid())


def evaluate(run, *overrides: str):
    """``python -m procrl.evaluate run=<run> protocol=robustness <overrides>``."""
    command = [sys.executable, "-m", "procrl.evaluate", f"run={run}", "protocol=robustness"]
    return subprocess.run([*command, *overrides], capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_evaluate_runs_the_drift_grid_of_the_column(tmp_path, capsys):
    vector_run(tmp_path, "woodberry", "internal_model")
    out = tmp_path / "evaluation" / "robustness-20261217-080000"  # as evaluate names it
    result = evaluate(
        tmp_path,
        "protocol.gains=[1.25]",
        "protocol.time_constants=[1]",
        "protocol.delays=[0]",
        "protocol.scaled_input_step=0",
        "baselines.optimum=false",
        f"hydra.run.dir={out}",
    )
    assert result.returncode == 0, result.stderr
    saved = json.loads((out / "robustness.json").read_text())
    rows = {row["cell"]: row for row in saved["cells"]}
    assert list(rows) == [
        "nominal",
        "xD ← R: gain ×1.25",
        "xD ← S: gain ×1.25",
        "xB ← R: gain ×1.25",
        "xB ← S: gain ×1.25",
        "output step +0.3 × its scale",
    ]
    assert (out / "robustness.png").is_file()
    assert "| xB ← S: gain ×1.25 |" in result.stdout
    pi_return = {name: row["controllers"]["PI (tuned)"]["return"] for name, row in rows.items()}
    assert all(math.isfinite(v) for v in pi_return.values())
    # every drift and the step change what the nominal PI meets
    assert len(set(pi_return.values())) == len(pi_return)
    assert rows["xB ← S: gain ×1.25"]["channel"] == [1, 1]
    # the report over runs reads it: a row per drift, no tracking figure for a matrix
    from procrl.reports.robustness_report import main as robustness_report

    robustness_report([str(tmp_path), "--out", str(out)])
    assert "| xB ← S: gain ×1.25 | " in (out / "robustness.md").read_text()
    assert "not drawn in robustness_tracking.png" in capsys.readouterr().out


def test_the_reactor_grid_needs_the_parameters_it_drifts(tmp_path, monkeypatch, capsys):
    from procrl.evaluate import cli

    vector_run(tmp_path, "cstr", "internal_model")
    argv = [f"run={tmp_path}", "protocol=robustness", f"hydra.run.dir={tmp_path / 'robustness'}"]
    code, output = run_main(cli, argv, monkeypatch, capsys)
    assert code == 2
    assert "procrl.evaluate: protocol=robustness on an ODE plant drifts parameters" in output
    assert "protocol.parameters='{ua: [0.9, 1.1]}'" in output
    assert not (tmp_path / "robustness").exists()
