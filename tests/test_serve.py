"""The OPC UA loop end to end: ``procrl.plant_server`` and ``procrl.serve`` as a user
runs them, in separate processes on this machine.

The session's smoke run from the tuned PI (conftest) serves every test. The loops on
the wall clock (marked ``realtime``: run alone, at a 20 ms period, 50 ms where every
sample must be clean) check that the loop settles the simulated plant, that its log
replays exactly through :class:`OnnxController` and how it rides through each fault;
the others, beside the rest of the suite, that bad settings and refused sessions end
it at start with one line that names them.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import math
import os
import queue
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import pytest

from procrl_runtime import ONNX_FILE, OnnxController, PIController
from procrl_runtime.opcua import PASSWORD_ENV, USER_ENV, make_certificate
from procrl_runtime.serve import UNREACHABLE
from procrl_runtime.supervisor import HOLD, PI, RL

# every test starts processes; the loops on the wall clock are marked realtime as well
pytestmark = pytest.mark.slow
PERIOD = 0.02  # [s] 50 samples a second: the paper plant's dt = 1 runs 50 times faster
# [s] the period of the loop whose every sample must be clean (the encrypted one): a read
# or write must land within read_timeout (half the period), which a busy 2-core machine
# misses now and then at 20 ms for a signed and encrypted write or for the first write of
# a session (the bumpless start's check holds either way)
CLEAN_PERIOD = 0.05
SETPOINT = 3.0
# samples of the clean loop: the tuned PI's step to 3 is within 1e-4 of it by sample 80
SETTLE_STEPS = 120
SETTLED = 0.01  # |y - setpoint| over the last samples: the velocity actor has no offset
REPLAY_TOLERANCE = 1e-6  # |u_logged - u_replayed|
STARTUP_S = 60.0  # a plant server imports torch: seconds on a busy machine


# --- processes ---------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int) -> str:
    return f"opc.tcp://127.0.0.1:{port}/procrl/"


class PlantServer:
    """``python -m procrl.plant_server`` (or ``command``: another plant server) in the
    background, ready once it says so."""

    def __init__(
        self,
        port: int,
        *overrides: str,
        env: dict | None = None,
        setpoint: object = SETPOINT,
        period: float = PERIOD,
        command: Sequence[str] = (sys.executable, "-m", "procrl.plant_server"),
    ) -> None:
        command = [
            *command,
            f"endpoint={endpoint(port)}",
            f"period={period}",
            f"initial_setpoint={setpoint}",
            *overrides,
        ]
        self.process = subprocess.Popen(
            command,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, **(env or {})},
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        deadline = time.monotonic() + STARTUP_S
        while not any("serving" in line for line in self.output):
            try:
                self.output.append(self.lines.get(timeout=max(0.0, deadline - time.monotonic())))
            except queue.Empty:
                self.stop()
                pytest.fail(f"the plant server did not start: {''.join(self.output)}")

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.put(line)

    def stop(self) -> int:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode


@contextlib.contextmanager
def plant_server(
    port: int,
    *overrides: str,
    env: dict | None = None,
    setpoint=SETPOINT,
    period=PERIOD,
    command: Sequence[str] = (sys.executable, "-m", "procrl.plant_server"),
):
    server = PlantServer(
        port, *overrides, env=env, setpoint=setpoint, period=period, command=command
    )
    try:
        yield server
    finally:
        server.stop()


def serve_command(
    run: Path, port: int, log_dir: Path, *overrides: str, period: float = PERIOD
) -> list[str]:
    return [
        sys.executable,
        "-m",
        "procrl.serve",
        f"run={run}",
        f"endpoint={endpoint(port)}",
        f"period={period}",
        f"hydra.run.dir={log_dir}",
        *overrides,
    ]


def serve(
    run: Path,
    port: int,
    log_dir: Path,
    *overrides: str,
    env: dict | None = None,
    period: float = PERIOD,
):
    return subprocess.run(
        serve_command(run, port, log_dir, *overrides, period=period),
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, **(env or {})},
    )


def samples(log_dir: Path) -> list[dict]:
    """The rows of samples.csv, numbers as floats (None where empty)."""
    with (log_dir / "samples.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        for key in ("y", "setpoint_read", "setpoint", "u_before", "u"):
            row[key] = float(row[key]) if row[key] else None
        row["events"] = [] if row["status"] == "ok" else row["status"].split(";")
    return rows


def replay(rows: list[dict], run: Path) -> float:
    """Largest |u_logged - u| over the samples the controller chose, replayed through a
    fresh OnnxController: reset at start, ``resume`` where the log says it resumed."""
    ctrl = OnnxController.load(run)
    ctrl.reset()
    worst, replayed = 0.0, 0
    for row in rows:
        if row["source"] != RL:
            continue
        if "resumed" in row["events"]:
            ctrl.resume(y=row["y"], setpoint=row["setpoint"], u=row["u_before"] or 0.0)
        u = ctrl.step(y=row["y"], setpoint=row["setpoint"])
        worst = max(worst, abs(u - row["u"]))
        replayed += 1
    assert replayed > 0
    return worst


def assert_every_write_is_safe(rows: list[dict], ctrl: OnnxController) -> None:
    """No sample wrote a non-finite or out-of-bounds input; a hold wrote the held one."""
    for row in rows:
        if row["u"] is not None:
            assert math.isfinite(row["u"]) and ctrl.u_min <= row["u"] <= ctrl.u_max, row
        if row["source"] == HOLD:
            assert row["u"] == row["u_before"], row


def assert_settled(rows: list[dict], last: int = 20) -> None:
    tail = [row["y"] for row in rows[-last:]]
    assert all(y is not None and abs(y - SETPOINT) < SETTLED for y in tail), tail
    print(
        f"settled: max |y - {SETPOINT}| over the last {last} samples = "
        f"{max(abs(y - SETPOINT) for y in tail):.2g}"
    )


# --- fixtures ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def exported(smoke_pi_run) -> Path:
    """A smoke run from the tuned PI, with the end-of-run PI, exported to ONNX."""
    ctrl = OnnxController.load(smoke_pi_run)
    assert ctrl.pi_gains is not None and ctrl.setpoint_range == (0.0, 5.0)
    return smoke_pi_run


@pytest.fixture(scope="module")
def certificates(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("certificates")
    paths = {}
    for name, role in (("serve", "client"), ("plant", "server"), ("stranger", "client")):
        paths[name], paths[f"{name}_key"] = make_certificate(folder / name, role=role, name=name)
    trusted = folder / "trusted"
    trusted.mkdir()
    (trusted / "serve.der").write_bytes(paths["serve"].read_bytes())
    paths["trusted"] = trusted
    return paths


def secure_settings(certificates: dict[str, Path], client: str = "serve") -> list[str]:
    return [
        f"security.certificate={certificates[client]}",
        f"security.private_key={certificates[f'{client}_key']}",
        f"security.server_certificate={certificates['plant']}",
    ]


CREDENTIALS = {USER_ENV: "operator", PASSWORD_ENV: "s3cret-for-tests"}


@pytest.fixture(scope="module")
def secure_server(certificates):
    """A plant server with Basic256Sha256 SignAndEncrypt, trusting serve's certificate
    only, admitting one user."""
    port = free_port()
    overrides = [
        f"security.certificate={certificates['plant']}",
        f"security.private_key={certificates['plant_key']}",
        f"security.trusted={certificates['trusted']}",
    ]
    with plant_server(port, *overrides, env=CREDENTIALS) as server:
        yield port, server


# --- the loop ----------------------------------------------------------------------------


@pytest.mark.realtime
def test_serve_settles_the_plant_and_its_log_replays_exactly(exported, certificates, tmp_path):
    """Encrypted, both certificates checked, a user and password: set-point 3 settles,
    and the logged inputs are the ONNX controller's on the logged outputs."""
    port = free_port()
    server_settings = [
        f"security.certificate={certificates['plant']}",
        f"security.private_key={certificates['plant_key']}",
        f"security.trusted={certificates['trusted']}",
        "wait_for_client=true",  # the plant's clock starts with serve's first input
    ]
    with plant_server(port, *server_settings, env=CREDENTIALS, period=CLEAN_PERIOD):
        result = serve(
            exported,
            port,
            tmp_path,
            *secure_settings(certificates),
            "start=rest",
            f"steps={SETTLE_STEPS}",
            env=CREDENTIALS,
            period=CLEAN_PERIOD,
        )
    assert result.returncode == 0, result.stderr
    assert f"{SETTLE_STEPS} samples (rl {SETTLE_STEPS}, pi 0, hold 0, faulty 0)" in result.stdout
    rows = samples(tmp_path)
    assert [row["sample"] for row in rows] == [str(k) for k in range(SETTLE_STEPS)]
    assert all(row["status"] == "ok" and row["source"] == RL for row in rows)
    assert_settled(rows)
    worst = replay(rows, exported)
    print(f"replay: max |u_logged - u_onnx| = {worst:.3g}")
    assert worst <= REPLAY_TOLERANCE
    log = (tmp_path / "serve.log").read_text()
    assert CREDENTIALS[PASSWORD_ENV] not in log + result.stdout + result.stderr
    assert "accepting the server's certificate" not in log  # it was pinned


DRIFT_STEPS = 640
OPERATOR = (
    "setpoint_changes=[{at: 30, value: 3}, {at: 160, value: 1}, {at: 290, value: 4}, "
    "{at: 420, value: 0}, {at: 550, value: 5}]"
)


@pytest.mark.realtime
def test_serve_logs_the_drift_statistic_and_flags_a_drifted_plant_once(paper_run, tmp_path):
    """The default controller (the internal model) on the paper plant with its gain
    × 0.75, noise of 1 % of the set-points' span, an operator's five set-point changes:
    ``model_drift`` from the second response on, one warning on the console and in
    serve.log; control is the controller's throughout. The nominal plant: no flag."""
    logs = {}
    for name, plant in (("drifted", ["plant.num=[0.0375]"]), ("nominal", [])):
        port, log = free_port(), tmp_path / name
        settings = ("security=none", "wait_for_client=true", "noise_std=0.05", OPERATOR)
        with plant_server(port, *settings, *plant, setpoint=0.0):
            result = serve(paper_run, port, log, "security=none", f"steps={DRIFT_STEPS}")
        assert result.returncode == 0, result.stderr
        logs[name] = (samples(log), result, (log / "serve.log").read_text())
    rows, result, serve_log = logs["drifted"]
    flagged = [int(row["sample"]) for row in rows if "model_drift" in row["events"]]
    # not before two responses (the smoke controller moves the output little: when
    # within those is benchmarks/drift_monitor.py's and test_drift's to say)
    assert flagged and flagged[0] > 160, flagged[:3]
    assert flagged == list(range(flagged[0], DRIFT_STEPS))  # it stays
    assert all(row["source"] == RL and row["u"] is not None for row in rows)
    statistic = [float(row["drift"]) for row in rows if row["drift"]]
    assert len(statistic) == len(rows) and max(statistic) > 23.93
    warning = "model_drift: the internal model no longer matches the plant"
    assert serve_log.count(warning) == 1
    assert warning in result.stdout + result.stderr
    # ... naming the next command: this log re-identified for this controller's run
    command = f"python -m procrl.identify data={tmp_path / 'drifted' / 'samples.csv'}"
    assert f"{command} init={paper_run.resolve()}" in serve_log
    nominal, _, nominal_log = logs["nominal"]
    assert not any("model_drift" in row["events"] for row in nominal)
    assert "model_drift" not in nominal_log


def rows_written(log_dir: Path) -> int:
    path = log_dir / "samples.csv"
    return max(0, len(path.read_text().splitlines()) - 1) if path.is_file() else 0


def wait_for_rows(log_dir: Path, rows: int, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + STARTUP_S
    while rows_written(log_dir) < rows:
        if process.poll() is not None or time.monotonic() > deadline:
            pytest.fail(f"serve ended or stalled before {rows} samples: {process.communicate()}")
        time.sleep(0.05)


@pytest.mark.realtime
def test_serve_hands_over_to_a_new_controller_on_sighup_and_refuses_a_bad_file(
    paper_run, smoke_pi_run, tmp_path
):
    """The internal-model controller runs from a file; mid-loop the file is replaced by
    the velocity actor and SIGHUP sent: it takes over at the next sample, its first input
    within one PI step of the plant's (the tuned PI's whole action on the error then,
    ``(kp + ki) |e|``), and settles the loop. Then a file that is no model, SIGHUP: it is
    refused, said once, and the velocity actor goes on."""
    deployed, port, log = tmp_path / "deployed.onnx", free_port(), tmp_path / "serve"
    shutil.copy(paper_run / ONNX_FILE, deployed)
    with plant_server(port, "security=none", "wait_for_client=true", setpoint=3.0):
        process = subprocess.Popen(
            serve_command(deployed, port, log, "security=none", "steps=500"),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        wait_for_rows(log, 150, process)
        shutil.copy(smoke_pi_run / ONNX_FILE, tmp_path / "next.onnx")
        os.replace(tmp_path / "next.onnx", deployed)  # as a deployment replaces a file
        process.send_signal(signal.SIGHUP)
        wait_for_rows(log, 300, process)
        deployed.write_bytes(b"not a model")
        process.send_signal(signal.SIGHUP)
        stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr
    rows = samples(log)
    replaced = [k for k, row in enumerate(rows) if "controller_replaced" in row["events"]]
    refused = [k for k, row in enumerate(rows) if "controller_refused" in row["events"]]
    assert len(replaced) == 1 and len(refused) == 1 and 150 <= replaced[0] < 300 <= refused[0]
    others = [(row["sample"], row["status"]) for row in rows if row["source"] != RL]
    assert not others, others
    k = replaced[0]
    assert all(row["drift"] for row in rows[:k]) and not any(row["drift"] for row in rows[k:])
    new = OnnxController.load(smoke_pi_run)
    kp, ki = new.pi_gains
    row = rows[k]
    assert abs(row["u"] - row["u_before"]) <= (abs(kp) + abs(ki)) * abs(3.0 - row["y"]) + 1e-9
    assert_settled(rows)
    serve_log = (log / "serve.log").read_text()
    assert serve_log.count("controller_replaced") == 1
    assert serve_log.count("controller_refused") == 1 and "does not load" in serve_log
    assert "controller_refused" in stdout + stderr
    assert "faulty 0" in stdout


FAULTS = (
    "faults=[{at: 40, samples: 3, y: .nan}, {at: 60, samples: 2, y: 1000}, {at: 80, stall: 1.0}]"
)
DISTURBANCE = ("disturbance.size=3", "disturbance.time=150")  # y truly leaves [0, 5]


def about(count: int, samples: int) -> bool:
    """Two unsynchronised clocks of one period: a plant sample is read 0 to 2 times."""
    return samples - 1 <= count <= samples + 1


@pytest.mark.realtime
def test_faults_hold_the_input_or_hand_over_to_the_pi_and_every_write_is_safe(exported, tmp_path):
    """serve run=<file.onnx>: the set-point range and the PI travel in the file, and the
    loop takes over at the input the plant has (start=bumpless, the default). Then a NaN
    and an absurd y are held over, a frozen server times the reads out, and a real
    disturbance that takes y out of the trained range hands over to the PI; each is
    logged, every input stays finite and in bounds, and the controller comes back
    without a bump."""
    alone = tmp_path / "alone.onnx"
    alone.write_bytes((exported / ONNX_FILE).read_bytes())
    port, log = free_port(), tmp_path / "log"
    settings = ("security=none", "wait_for_client=true", FAULTS, *DISTURBANCE)
    with plant_server(port, *settings) as server:
        result = serve(alone, port, log, "security=none", "fallback=pi", "steps=400")
    assert server.process.returncode == 0
    assert result.returncode == 0, result.stderr
    assert "neither signed nor encrypted" in result.stderr  # security=none warns
    # the console names the endpoint and the files, and shows the first sample at once
    assert f"procrl-serve: serving {endpoint(port)}" in result.stdout
    assert f"samples: {log / 'samples.csv'}; events: {log / 'serve.log'}" in result.stdout
    assert " sample 0: y " in result.stdout
    rows = samples(log)
    # bumpless: the controller's first sample (the first one, unless a slow first read
    # of the session was held) continues from the input the plant at rest holds
    first = next(row for row in rows if row["source"] == RL)
    assert "resumed" in first["events"] and first["u_before"] == 0.0
    ctrl = OnnxController.load(exported)
    assert_every_write_is_safe(rows, ctrl)
    by_event: dict[str, list[dict]] = {}
    for row in rows:
        for event in row["events"]:
            by_event.setdefault(event, []).append(row)
    print("faults:", {event: len(rows) for event, rows in sorted(by_event.items())})
    assert about(len(by_event["y_nonfinite"]), 3)
    assert about(len(by_event["y_out_of_range"]), 2)
    held = by_event["y_nonfinite"] + by_event["y_out_of_range"] + by_event["read_timeout"]
    assert all(r["source"] == HOLD for r in held)
    assert len(by_event["read_timeout"]) >= 10  # a second frozen, at 50 samples a second
    outside = by_event["y_outside_training"]
    assert outside and all(r["source"] == PI and r["y"] > 5.5 for r in outside)
    assert len(by_event["resumed"]) >= 4  # back after each fault
    # the PI continued from the input the plant had and the previous sample's error
    kp, ki = ctrl.pi_gains
    index = {row["sample"]: k for k, row in enumerate(rows)}
    for row in outside:
        before = rows[index[row["sample"]] - 1]
        error = row["setpoint"] - row["y"]
        previous = before["setpoint"] - before["y"] if before["y"] is not None else error
        pi = PIController(kp, ki, ctrl.u_min, ctrl.u_max)
        pi.track(y=0.0, setpoint=previous, u=row["u_before"])
        assert row["u"] == pytest.approx(pi.step(y=row["y"], setpoint=row["setpoint"]), abs=1e-9)
    assert replay(rows, exported) <= REPLAY_TOLERANCE
    assert_settled(rows)  # offset-free under the disturbance too
    events = (log / "serve.log").read_text()
    for event in ("y_nonfinite", "y_out_of_range", "read_timeout", "y_outside_training"):
        assert f": {event} (" in events and f": {event} cleared" in events


def read_u(port: int) -> float:
    from asyncua import Client

    async def read() -> float:
        async with Client(endpoint(port)) as client:
            return await client.get_node("ns=2;s=u").read_value()

    return asyncio.run(read())


@pytest.mark.realtime
def test_the_loop_rides_through_a_server_restart_and_a_signal_leaves_safe_u(exported, tmp_path):
    """The plant server is stopped mid-run and started again: the loop holds, logs the
    outage, reconnects by itself and resumes; SIGTERM then ends it with safe_u written."""
    port = free_port()
    command = serve_command(
        exported, port, tmp_path, "security=none", "reconnect_max_delay=1", "safe_u=0.5"
    )
    first = PlantServer(port, "security=none")
    loop = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: len(rows_so_far(tmp_path)) > 100, "the loop's first 100 samples")
        first.stop()
        time.sleep(1.0)
        with plant_server(port, "security=none"):
            wait_for(
                lambda: sum("resumed" in r["events"] for r in rows_so_far(tmp_path)) >= 2,
                "the loop to resume after the restart",
            )
            time.sleep(3.0)  # settle again
            loop.send_signal(signal.SIGTERM)
            _, stderr = loop.communicate(timeout=30)
            u_left = read_u(port)
    finally:
        if loop.poll() is None:
            loop.kill()
        first.stop()
    assert loop.returncode == 0, stderr
    rows = samples(tmp_path)
    ctrl = OnnxController.load(exported)
    assert_every_write_is_safe(rows, ctrl)
    lost = [k for k, row in enumerate(rows) if "disconnected" in row["events"]]
    assert len(lost) >= 10
    # the outage: from the first sample held for it to the first one the controller
    # chose again; every sample in it is held for an unreachable plant (the first read
    # after asyncua reconnects may still fail, and asyncua may drop a fresh session once)
    start = lost[0]
    while rows[start - 1]["source"] == HOLD:
        start -= 1
    end = next(k for k in range(lost[0], len(rows)) if rows[k]["source"] != HOLD)
    for row in rows[lost[0] : end]:
        assert set(row["events"]) <= set(UNREACHABLE), row
    back = rows[end]
    outage = rows[start:end]
    assert len({row["u_before"] for row in outage}) == 1  # held: one input
    # the restarted plant holds u = 0: the loop continues from what the plant has
    assert back["events"] == ["u_changed", "resumed"] and back["u_before"] == 0.0
    assert back["source"] == RL
    print(
        f"restart: {len(outage)} samples held at u = {outage[0]['u_before']:.4f}, then "
        f"resumed from the restarted plant's u = {back['u_before']}"
    )
    assert replay(rows, exported) <= REPLAY_TOLERANCE
    assert_settled(rows)
    assert u_left == 0.5
    log = (tmp_path / "serve.log").read_text()
    assert "stopped by a signal" in log and "safe_u = 0.5 written" in log
    assert ": disconnected (" in log and ": disconnected cleared" in log


def rows_so_far(log_dir: Path) -> list[dict]:
    try:
        return samples(log_dir)[:-1]  # the last line may be half written
    except (FileNotFoundError, ValueError, TypeError):
        return []


def wait_for(condition, what: str, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.1)


# --- a bad start ends the loop with a message -------------------------------------------


@pytest.mark.parametrize(
    ("settings", "code", "message"),
    [
        (
            ["nodes.y='ns=2;s=level'"],
            2,
            "nodes.y=ns=2;s=level: the server answers BadNodeIdUnknown",
        ),
        (["nodes.u='ns=2;s=y'"], 2, "nodes.u=ns=2;s=y is not writable"),
        (["client=stranger"], 2, "rejected this client's certificate (BadCertificateUntrusted)"),
        (["pin=stranger"], 2, "presents a certificate (SHA-256"),
        (["password=wrong"], 2, "refused the session's identity"),
        (["security=none"], 2, "offers no endpoint without security"),
    ],
)
def test_a_bad_start_exits_with_one_line_naming_it(
    exported, certificates, secure_server, tmp_path, settings, code, message
):
    port, _ = secure_server
    client, pin, env, extra = "serve", "plant", dict(CREDENTIALS), []
    for setting in settings:
        if setting.startswith("client="):
            client = setting.partition("=")[2]
        elif setting.startswith("pin="):
            pin = setting.partition("=")[2]
        elif setting.startswith("password="):
            env[PASSWORD_ENV] = setting.partition("=")[2]
        else:
            extra.append(setting)
    security = (
        []
        if "security=none" in extra
        else [
            f"security.certificate={certificates[client]}",
            f"security.private_key={certificates[f'{client}_key']}",
            f"security.server_certificate={certificates[pin]}",
        ]
    )
    result = serve(exported, port, tmp_path / "serve", *security, *extra, "steps=3", env=env)
    assert result.returncode == code, result.stderr
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("procrl-serve: ") and message in last, result.stderr
    assert not (tmp_path / "serve").exists()  # a loop that never sampled leaves no folder
    assert "Traceback" not in result.stderr
    assert env[PASSWORD_ENV] not in result.stderr + result.stdout


def test_an_unreachable_server_exits_1_naming_the_endpoint(exported, tmp_path):
    port = free_port()
    result = serve(exported, port, tmp_path, "security=none", "steps=3")
    assert result.returncode == 1
    assert f"cannot reach {endpoint(port)}" in result.stderr
    assert "Traceback" not in result.stderr


def deploy_config(name: str, *overrides: str):
    """The runtime's packaged ``serve`` or ``plant_server`` config, ``security=none``
    unless given."""
    from hydra import compose, initialize_config_dir

    from procrl_runtime.files import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(name, overrides=["security=none", *overrides])


def serve_config(*overrides: str):
    return deploy_config("serve", "run=unused", *overrides)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["endpoint=http://localhost:4840"], "is not an OPC UA address"),
        (["period=0"], "period=0.0 must be > 0"),
        (["steps=0"], "steps=0 must be a whole number >= 1"),
        (["fallback=pid"], "fallback='pid' must be one of hold, pi"),
        (["start=warm"], "start='warm' must be bumpless or rest"),
        (["safe_u=99"], "safe_u=99.0 is outside the controller's input range [-10.0, 30.0]"),
        (["y_range=[5,1]"], "y_range=[5.0, 1.0]: low must be below high"),
        (["read_timeout=-1"], "read_timeout=-1.0 must be > 0"),
        (["nodes.y=['ns=2;s=a','ns=2;s=b']"], "nodes.y lists 2 node ids; the controller has 1"),
        (["nodes.u='ns=2;q=u'"], "is not an OPC UA node id"),
        (["security=sign_encrypt"], "needs security.certificate=<file>"),
        (["endpoint=opc.tcp://host:port/"], "has no valid port"),
        (["nodes=3"], "give nodes.y, nodes.setpoint and nodes.u"),
        (["+security.pass=x"], "security.pass is not a security setting"),
    ],
)
def test_bad_serve_settings_are_named(exported, overrides, message):
    from procrl_runtime.serve import ServeError, ServeSettings

    with pytest.raises(ServeError, match=re.escape(message)) as error:
        ServeSettings.from_config(serve_config(*overrides), OnnxController.load(exported))
    assert error.value.code == 2


def test_a_short_loop_reports_ten_times_and_a_long_one_every_minute(exported):
    from procrl_runtime.serve import ServeSettings

    ctrl = OnnxController.load(exported)
    settings = ServeSettings.from_config(serve_config("period=0.02", "steps=300"), ctrl)
    assert settings.report_every == pytest.approx(0.6)  # 6 s of samples: a line each 0.6 s
    assert ServeSettings.from_config(serve_config(), ctrl).report_every == 60.0
    steps = ServeSettings.from_config(serve_config("steps=100000", "report_every=5"), ctrl)
    assert steps.report_every == 5.0


def test_a_secure_loop_needs_the_servers_certificate_or_says_any(exported, certificates):
    from procrl_runtime.serve import ServeError, ServeSettings

    ctrl = OnnxController.load(exported)
    secure = [
        "security=sign_encrypt",
        f"security.certificate={certificates['serve']}",
        f"security.private_key={certificates['serve_key']}",
    ]
    with pytest.raises(ServeError, match=re.escape("security.server_certificate=<file> is")):
        ServeSettings.from_config(serve_config(*secure), ctrl)
    settings = ServeSettings.from_config(
        serve_config(*secure, "security.server_certificate=any"), ctrl
    )
    assert settings.security.server_certificate == "any"


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["run=/nonexistent/run"], "no exported controller at /nonexistent/run"),
        (["period=0"], "period=0.0 must be > 0"),
        (["nodes.y=ns=2;s=y"], "quote the node id for hydra"),
        (["+security.password=x"], "never read from the command line"),
        (["peroid=1"], "did you mean 'period'?"),
    ],
)
def test_bad_serve_settings_exit_2_before_connecting(exported, tmp_path, overrides, message):
    log_dir = tmp_path / "serve"
    result = serve(exported, free_port(), log_dir, "security=none", *overrides)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr, result.stderr
    assert not log_dir.exists()  # nothing started: no run folder left


def test_a_run_without_its_onnx_file_names_the_export_command(tmp_path):
    result = serve(tmp_path, free_port(), tmp_path / "log", "security=none")
    assert result.returncode == 2
    assert "python -m procrl.export run=<run dir>" in result.stderr


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["endpoint=localhost:4840"], "write endpoint=opc.tcp://HOST:PORT/PATH"),
        (["endpoint=opc.tcp://0.0.0.0:99999/"], "has no valid port"),
        (["faults=3"], "faults=3 must be a list"),
        (["faults=[{at: 3}]"], "faults[0] needs exactly one of y"),
        (["faults=[{at: -1, y: 2}]"], "faults[0].at=-1 must be a whole number >= 0"),
        (["faults=[{at: 1, y: abc}]"], "faults[0].y='abc' must be a number or nan"),
        (["faults=[{at: 1, stall: 0}]"], "faults[0].stall=0 must be > 0"),
        (["faults=[{at: 1, y: 2, when: 3}]"], "faults[0] has unknown keys ['when']"),
        (["noise_std=-1"], "noise_std=-1 must be >= 0"),
        (["initial_setpoint=abc"], "initial_setpoint='abc' must be a finite number"),
        (["steps=0"], "steps=0 must be a whole number >= 1"),
        (["disturbance.time=-2"], "disturbance.time=-2 must be a whole number >= 0"),
        (["setpoint_changes=3"], "setpoint_changes=3 must be a list"),
        (["setpoint_changes=[{at: 3}]"], "write {at: <sample>, value: <number>}"),
        (["setpoint_changes=[{at: -3, value: 1}]"], "setpoint_changes[0].at=-3 must be a whole"),
        (["setpoint_changes=[{at: 3, value: x}]"], "value='x' must be a finite"),
    ],
)
def test_bad_plant_server_settings_are_named(overrides, message):
    from procrl_runtime.opcua import OpcUaSettingsError
    from procrl_runtime.plant_settings import PlantServerError, check

    with pytest.raises((PlantServerError, OpcUaSettingsError), match=re.escape(message)):
        check(deploy_config("plant_server", *overrides))


def plant_server_run(*overrides: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "procrl.plant_server", "security=none", *overrides],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["period=0"], "period=0 must be > 0"),
        (["+security.password=x"], "never read from the command line"),
    ],
)
def test_bad_plant_server_settings_exit_2_with_one_line(overrides, message):
    result = plant_server_run(*overrides)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr, result.stderr


def test_an_unstable_plant_ends_the_plant_server_with_one_line(monkeypatch, capsys):
    """Through the command's entry point in this process (the plant imports torch: seconds
    for a new interpreter; the command's refusals as a process: the test above)."""
    from conftest import run_main
    from procrl.deploy.plant_server import cli

    code, output = run_main(cli, ["security=none", "plant.den=[1,-1.2]"], monkeypatch, capsys)
    assert code == 2, output
    (line,) = output.strip().splitlines()
    assert line.startswith("procrl-plant-server: ") and "unstable" in line


def test_a_taken_port_is_a_clear_error(secure_server):
    port, _ = secure_server
    result = plant_server_run(f"endpoint={endpoint(port)}")
    assert result.returncode == 2
    assert "cannot listen there" in result.stderr and "Traceback" not in result.stderr


def test_the_loop_imports_no_torch():
    code = (
        "import sys, procrl.serve, procrl_runtime.supervisor, procrl_runtime.opcua, "
        "procrl.certificate, procrl.plant_server; print('torch' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.stdout.strip() == "False", result.stderr
