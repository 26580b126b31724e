"""The deployed loop of a plant with several outputs and inputs, or an ODE plant:
``procrl.plant_server`` serving the reactor's named nodes and ``procrl.serve`` running an
exported controller over node lists (processes, as a user runs them), and the
supervisor's rules on arrays (no server)."""

from __future__ import annotations

import csv
import itertools

import numpy as np
import pytest
from test_serve import free_port, plant_server, serve

from conftest import vector_run
from procrl.deploy.export import export
from procrl_runtime import OnnxController
from procrl_runtime.supervisor import HOLD, PI, RL, Reading, Supervisor

REACTOR_NODES = [
    "nodes.y=['ns=2;s=Ca']",
    "nodes.setpoint=['ns=2;s=setpoint.Ca']",
    "nodes.u=['ns=2;s=Tc']",
    "nodes.y_aux=['ns=2;s=T']",
]


@pytest.fixture(scope="module")
def reactor(tmp_path_factory):
    """A run directory of a small untrained reactor controller, exported (the actor
    alone: its log replays sample by sample; the internal model's parity is
    tests/test_vector_controller.py's)."""
    run = tmp_path_factory.mktemp("reactor")
    vector_run(run, "cstr", "none")
    export(run)
    return run


@pytest.fixture(scope="module")
def column(tmp_path_factory):
    run = tmp_path_factory.mktemp("column")
    vector_run(run, "woodberry", "none")
    export(run)
    return run


def rows_of(log_dir) -> list[dict]:
    with (log_dir / "samples.csv").open() as handle:
        return list(csv.DictReader(handle))


@pytest.mark.slow
@pytest.mark.realtime
def test_the_reactor_loop_runs_over_named_nodes_and_its_log_replays(reactor, tmp_path):
    port = free_port()
    with plant_server(port, "plant=cstr", "security=none", setpoint=0.9) as server:
        result = serve(reactor, port, tmp_path, "security=none", "steps=60", *REACTOR_NODES)
    assert result.returncode == 0, result.stderr
    assert "'ns=2;s=setpoint.Ca'" in "".join(server.output)  # the server names them
    rows = rows_of(tmp_path)
    assert list(rows[0]) == [
        "time_utc",
        "elapsed_s",
        "sample",
        "y.Ca",
        "y_aux.T",
        "setpoint_read.Ca",
        "setpoint.Ca",
        "u_before.Tc",
        "u.Tc",
        "written",
        "source",
        "status",
    ]
    assert len(rows) == 60
    # a loaded machine may time out a read now and then (a hold): the rest is the actor's
    assert sum(r["source"] == RL for r in rows) >= 50
    # the plant starts at rest at Tc = 300 K, Ca 0.8773, T 324.5: what the loop read first
    assert float(rows[0]["u_before.Tc"]) == 300.0
    assert abs(float(rows[0]["y.Ca"]) - 0.87725) < 1e-4
    assert abs(float(rows[0]["y_aux.T"]) - 324.475) < 1e-2
    assert float(rows[0]["setpoint.Ca"]) == 0.9
    # a fresh controller, resumed where the log says, gives every logged input
    ctrl = OnnxController.load(reactor)
    ctrl.reset()
    worst = 0.0
    for row in rows:
        if row["source"] != RL:
            continue
        sample = dict(
            y=[float(row["y.Ca"])],
            setpoint=[float(row["setpoint.Ca"])],
            y_aux=[float(row["y_aux.T"])],
        )
        if "resumed" in row["status"]:
            ctrl.resume(u=[float(row["u_before.Tc"])], **sample)
        worst = max(worst, abs(ctrl.step(**sample)[0] - float(row["u.Tc"])))
    assert worst < 1e-6
    # and the plant held what was written: the input read is the one written before
    for before, after in itertools.pairwise(rows):
        if before["written"] == "1":
            assert float(after["u_before.Tc"]) == float(before["u.Tc"])


@pytest.mark.slow
def test_the_column_needs_a_node_per_signal_and_names_them(column, tmp_path):
    result = serve(column, free_port(), tmp_path, "security=none", "steps=5")
    assert result.returncode == 2
    assert (
        "nodes.y lists 1 node ids; the controller has 2 outputs (xD, xB; procrl-plant-server "
        "serves them as 'ns=2;s=xD' 'ns=2;s=xB'): give 2, as a list: nodes.y=[…]"
    ) in result.stderr
    result = serve(
        column,
        free_port(),
        tmp_path / "b",
        "security=none",
        "safe_u=0.5",
        "nodes.y=['ns=2;s=xD','ns=2;s=xB']",
        "nodes.setpoint=['ns=2;s=a','ns=2;s=b']",
        "nodes.u=['ns=2;s=R','ns=2;s=S']",
    )
    assert result.returncode == 2
    assert "safe_u=0.5: give one input per actuator (2, R, S)" in result.stderr


def test_the_supervisor_holds_clips_and_hands_over_per_output(column):
    controller = OnnxController.load(column)
    pi = controller.tuned_pi()
    sup = Supervisor(
        controller,
        y_range=(-3.0, 3.0),
        setpoint_range=(-1.0, 1.0),
        fallback="pi",
        pi=pi,
        u_start=np.zeros(2),
    )
    first = sup.decide(Reading(y=np.zeros(2), setpoint=np.array([0.5, 2.0]), u=np.zeros(2)))
    sup.applied(True)
    assert first.source == RL and first.u.shape == (2,)
    np.testing.assert_array_equal(first.setpoint, [0.5, 1.0])  # only xB's clipped
    assert "setpoint_clipped" in first.events
    # one output not finite: hold both inputs where they are
    held = sup.decide(Reading(y=np.array([0.1, np.nan]), setpoint=np.zeros(2), u=first.u))
    sup.applied(True)
    assert held.source == HOLD and held.events == ["y_nonfinite"]
    np.testing.assert_array_equal(held.u, first.u)
    # one output beyond plausible: a sensor fault, held too
    fault = sup.decide(Reading(y=np.array([0.1, 5.0]), setpoint=np.zeros(2), u=first.u))
    sup.applied(True)
    assert fault.source == HOLD and fault.events == ["y_out_of_range"]
    # one output outside the trained range (±1.2): the decentralised PI takes over from
    # the inputs the plant holds, its error continued from the previous sample
    y = np.array([0.1, 1.5])
    handed = sup.decide(Reading(y=y, setpoint=np.zeros(2), u=first.u))
    pi.reset()
    pi.track(y=y, setpoint=np.zeros(2), u=first.u)
    np.testing.assert_allclose(handed.u, pi.step(y=y, setpoint=np.zeros(2)), atol=1e-12)
    assert handed.source == PI and "y_outside_training" in handed.events
    sup.applied(True)
    # back inside: the controller resumes from the input the PI left
    back = sup.decide(Reading(y=np.array([0.1, 0.2]), setpoint=np.zeros(2), u=handed.u))
    assert back.source == RL and "resumed" in back.events
    assert np.all((back.u >= -1.0) & (back.u <= 1.0))
