"""Run an exported controller against a plant over OPC UA: ``python -m procrl.serve``.

``python -m procrl.serve run=<run dir or .onnx> endpoint=opc.tcp://HOST:PORT/PATH
nodes.y=<id> nodes.setpoint=<id> nodes.u=<id> period=<s> [steps=N]`` (hydra config
``serve``). Every ``period`` it reads ``y`` and the set-point, asks
:class:`procrl.deploy.supervisor.Supervisor` for the input (the ONNX controller, the held input
or the tuned PI) and writes ``u``. Every sample goes to ``samples.csv`` in its run folder
(hydra's, ``outputs/serve/<date>/<time>/``), events to ``serve.log`` there, and a line a
minute to the console.

The connection is asyncua's client with its supervisor's reconnection (exponential
back-off up to ``reconnect_max_delay``); procrl adds the sample clock, the read
timeouts and the checks at start: every node exists and holds a number, the input
nodes are writable. SIGINT and SIGTERM end the loop after the current sample, writing
``safe_u`` if it is set. Imports no torch: on a target, procrl with numpy,
onnxruntime, asyncua and hydra-core is enough.

Exit codes: 0 when the loop ends (steps done or a signal), 1 when the server cannot be
reached at start, 2 for bad input (a setting, a node id, a certificate, credentials).
"""

from __future__ import annotations

import asyncio
import csv
import logging
import math
import signal
import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from procrl.deploy.opcua import (
    ANY_SERVER,
    NONE_WARNING,
    PASSWORD_ENV,
    USER_ENV,
    OpcUaSettingsError,
    Security,
    certificate_der,
    check_command_line,
    check_endpoint,
    credentials,
    fingerprint,
    node_ids,
    stop_on_signals,
)
from procrl.deploy.supervisor import (
    FALLBACKS,
    PLAUSIBLE_MARGIN,
    TRAINED_MARGIN,
    Decision,
    Reading,
    Supervisor,
    widened,
)
from procrl.files import CONF_DIR, HYDRA_DIR, remove_unused_run_dir
from procrl.runtime import OnnxController

PROG = "procrl.serve"
SAMPLES_FILE = "samples.csv"  # one row per sample, in the serve run folder
LOG_FILE = "serve.log"
COLUMNS = (
    "time_utc",  # when the sample was read (ISO 8601, UTC)
    "elapsed_s",  # seconds since the loop started
    "sample",  # 0, 1, …
    "y",  # the output read (empty when none)
    "setpoint_read",  # the set-point read
    "setpoint",  # the set-point used (clipped to the trained range)
    "u_before",  # the input the plant had before this sample
    "u",  # the input chosen: the controller's, the PI's or the one held (empty: none yet)
    "written",  # 1 if u was written to the plant in this sample, else 0
    "source",  # rl, pi or hold
    "status",  # ok, or the sample's events joined by ';'
)
CONNECT_TIMEOUT_S = 10.0
UNREACHABLE = ("read_timeout", "read_failed", "disconnected")  # Reading.problem values
SAFE_U_TRIES_S = 5.0  # how long the end of the loop tries to write safe_u
log = logging.getLogger(PROG)


class ServeError(Exception):
    """The loop cannot start or end as asked; ``code`` is the exit status (1: the server
    unreachable, 2: bad input, 3: safe_u not written)."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class ServeSettings:
    """The ``serve`` config, checked (see ``conf/serve.yaml`` for each field)."""

    endpoint: str
    y_nodes: list[str]
    setpoint_nodes: list[str]
    u_nodes: list[str]
    period: float
    steps: int | None
    start: str
    fallback: str
    safe_u: float | None
    y_range: tuple[float, float]
    setpoint_range: tuple[float, float]
    trained_range: tuple[float, float]
    read_timeout: float
    reconnect_max_delay: float
    report_every: float
    security: Security

    @classmethod
    def from_config(cls, cfg: DictConfig, controller: OnnxController) -> ServeSettings:
        try:
            check_endpoint(str(cfg.endpoint))
        except OpcUaSettingsError as error:
            raise ServeError(str(error)) from None
        nodes = cfg.get("nodes")
        nodes = OmegaConf.to_container(nodes, resolve=True) if OmegaConf.is_dict(nodes) else nodes
        if not isinstance(nodes, dict) or not {"y", "setpoint", "u"} <= set(nodes):
            raise ServeError(
                f"nodes={nodes!r}: give nodes.y, nodes.setpoint and nodes.u (node ids)"
            )
        try:
            y, sp, u = (node_ids(k, nodes[k]) for k in ("y", "setpoint", "u"))
            security = Security.from_config(OmegaConf.to_container(cfg.security, resolve=True))
        except OpcUaSettingsError as error:
            raise ServeError(str(error)) from None
        if security.secure and security.server_certificate is None:
            raise ServeError(
                "security.server_certificate=<file> is required: the server's certificate "
                "(python -m procrl.plant_server's is the .der given to it), or "
                f"security.server_certificate={ANY_SERVER} to accept whichever the server "
                "presents (its fingerprint is printed)"
            )
        n_y, n_u = 1, 1  # what the runtime steps (procrl.runtime: SISO controllers)
        for name, ids, size in (("y", y, n_y), ("setpoint", sp, n_y), ("u", u, n_u)):
            if len(ids) != size:
                raise ServeError(
                    f"nodes.{name} lists {len(ids)} node ids; the controller has {size} "
                    f"{'output' if name != 'u' else 'input'}: give {size}"
                )
        period = _positive("period", cfg.period)
        steps = cfg.steps
        if steps is not None and (
            isinstance(steps, bool) or not isinstance(steps, int) or steps < 1
        ):
            raise ServeError(
                f"steps={steps!r} must be a whole number >= 1, or null (run until stopped)"
            )
        if cfg.start not in ("bumpless", "rest"):
            raise ServeError(f"start={cfg.start!r} must be bumpless or rest")
        if cfg.fallback not in FALLBACKS:
            raise ServeError(f"fallback={cfg.fallback!r} must be one of {', '.join(FALLBACKS)}")
        if cfg.fallback == "pi" and controller.pi_gains is None:
            raise ServeError(
                "fallback=pi: the exported file holds no tuned PI (the run has no "
                "comparison in metrics.json, or the file was exported by an older procrl): "
                "export the run again, or use fallback=hold"
            )
        safe_u = cfg.safe_u
        if safe_u is not None:
            safe_u = _number("safe_u", safe_u)
            if not controller.u_min <= safe_u <= controller.u_max:
                raise ServeError(
                    f"safe_u={safe_u} is outside the controller's input range "
                    f"[{controller.u_min}, {controller.u_max}]"
                )
        trained = controller.setpoint_range
        setpoint_range = _range("setpoint_range", cfg.setpoint_range) or trained
        if setpoint_range is None:
            raise ServeError(
                "the exported file does not say which set-points the controller was trained "
                "for (exported without the run's config.yaml): give setpoint_range=[low,high]"
            )
        if (
            trained is not None
            and not trained[0] <= setpoint_range[0] <= setpoint_range[1] <= trained[1]
        ):
            log.warning(
                "setpoint_range=%s goes beyond the set-points the controller was trained for, %s",
                list(setpoint_range),
                list(trained),
            )
        trusted = trained or setpoint_range  # the set-points the controller is trusted on
        y_range = _range("y_range", cfg.y_range) or widened(trusted, PLAUSIBLE_MARGIN)
        read_timeout = cfg.read_timeout
        read_timeout = (
            0.5 * period if read_timeout is None else _positive("read_timeout", read_timeout)
        )
        return cls(
            endpoint=str(cfg.endpoint),
            y_nodes=y,
            setpoint_nodes=sp,
            u_nodes=u,
            period=period,
            steps=steps,
            start=cfg.start,
            fallback=cfg.fallback,
            safe_u=safe_u,
            y_range=y_range,
            setpoint_range=setpoint_range,
            trained_range=widened(trusted, TRAINED_MARGIN),
            read_timeout=read_timeout,
            reconnect_max_delay=_positive("reconnect_max_delay", cfg.reconnect_max_delay),
            report_every=_positive("report_every", cfg.report_every),
            security=security,
        )


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ServeError(f"{name}={value!r} must be a finite number")
    return float(value)


def _positive(name: str, value: Any) -> float:
    value = _number(name, value)
    if value <= 0:
        raise ServeError(f"{name}={value} must be > 0 [seconds]")
    return value


def _range(name: str, value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        low, high = (_number(name, v) for v in value)
    except (TypeError, ValueError):
        raise ServeError(f"{name}={value!r} must be [low, high]") from None
    if not low < high:
        raise ServeError(f"{name}=[{low}, {high}]: low must be below high")
    return low, high


def load_controller(run: str) -> OnnxController:
    """The exported controller of a run directory, or an ``.onnx`` file."""
    try:
        return OnnxController.load(run)
    except (FileNotFoundError, ValueError, ImportError) as error:
        raise ServeError(f"run={run}: {error}") from None


class Plant:
    """The OPC UA side of the loop: one asyncua client, its nodes and the reads and
    writes of one sample, each bounded by a timeout."""

    def __init__(self, settings: ServeSettings) -> None:
        from asyncua import Client

        self.settings = settings
        self.client = Client(
            settings.endpoint,
            timeout=max(settings.read_timeout, 1.0),
            watchdog_intervall=1.0,
        )
        self.client.name = self.client.description = PROG
        self._u_types: list[Any] = []

    async def connect(self) -> None:
        security, client = self.settings.security, self.client
        if security.secure:
            await self._secure()
        else:
            log.warning(NONE_WARNING)
        user = credentials(security)
        if user is not None and not security.secure:
            log.warning("security=none: the password goes over the network in clear text")
        if user is not None:
            client.set_user(user[0])
            client.set_password(user[1])
        try:
            await asyncio.wait_for(
                client.connect(
                    auto_reconnect=True,
                    reconnect_max_delay=self.settings.reconnect_max_delay,
                    reconnect_request_timeout=self.settings.read_timeout,
                ),
                CONNECT_TIMEOUT_S,
            )
        except Exception as error:
            raise _connect_error(self.settings.endpoint, error, user is not None) from None

    async def _secure(self) -> None:
        """Pick the server's endpoint for the policy and mode, check its certificate
        against ``security.server_certificate`` when given, then set the security."""
        from asyncua import Client, ua
        from asyncua.crypto import security_policies

        security = self.settings.security
        policy = security_policies.SecurityPolicyBasic256Sha256
        mode = getattr(ua.MessageSecurityMode, security.mode)
        uri = security.application_uri()
        if uri:
            self.client.application_uri = uri
        try:
            endpoints = await asyncio.wait_for(
                self.client.connect_and_get_server_endpoints(), CONNECT_TIMEOUT_S
            )
        except Exception as error:
            raise _connect_error(self.settings.endpoint, error, False) from None
        try:
            endpoint = Client.find_endpoint(endpoints, mode, policy.URI)
        except ua.UaError:
            offered = sorted(
                {
                    f"{e.SecurityPolicyUri.rsplit('#', 1)[-1]} {e.SecurityMode.name}"
                    for e in endpoints
                }
            )
            raise ServeError(
                f"{self.settings.endpoint} offers no {security.policy} {security.mode} "
                f"endpoint; it offers: {', '.join(offered)}"
            ) from None
        presented = _first_certificate(endpoint.ServerCertificate)
        if security.server_certificate != ANY_SERVER:
            pinned = certificate_der(security.server_certificate, "security.server_certificate")
            if pinned != presented:
                raise ServeError(
                    f"the server at {self.settings.endpoint} presents a certificate "
                    f"(SHA-256 {fingerprint(presented)}) that is not "
                    f"security.server_certificate={security.server_certificate} "
                    f"(SHA-256 {fingerprint(pinned)}): refusing to connect; if the server's "
                    "certificate was renewed, give its new one"
                )
        else:
            log.warning(
                "accepting the server's certificate (SHA-256 %s); pin it with "
                "security.server_certificate=<file>",
                fingerprint(presented),
            )
        await self.client.set_security(
            policy,
            security.certificate,
            security.private_key,
            server_certificate=presented,
            mode=mode,
        )

    async def check_nodes(self) -> float | None:
        """Every node exists and holds a number, the input nodes are writable; returns
        the input the plant has now (None if it holds none)."""
        from asyncua import ua

        settings = self.settings
        ids = [*settings.y_nodes, *settings.setpoint_nodes, *settings.u_nodes]
        names = (
            [f"nodes.y={i}" for i in settings.y_nodes]
            + [f"nodes.setpoint={i}" for i in settings.setpoint_nodes]
            + [f"nodes.u={i}" for i in settings.u_nodes]
        )
        self.nodes = [self.client.get_node(i) for i in ids]
        n_y = len(settings.y_nodes)
        try:
            values = await asyncio.wait_for(
                self.client.read_attributes(self.nodes), CONNECT_TIMEOUT_S
            )
            access = await asyncio.wait_for(
                self.client.read_attributes(self.nodes[2 * n_y :], ua.AttributeIds.UserAccessLevel),
                CONNECT_TIMEOUT_S,
            )
        except (TimeoutError, ConnectionError, OSError, ua.UaError) as error:
            raise ServeError(
                f"{settings.endpoint} did not answer the first read of the nodes "
                f"({type(error).__name__}): is the server overloaded?",
                code=1,
            ) from None
        for name, value in zip(names, values, strict=True):
            if not value.StatusCode.is_good():
                reason = value.StatusCode.name
                hint = " (no such node on the server)" if "NodeId" in reason else ""
                raise ServeError(f"{name}: the server answers {reason}{hint}")
            held = value.Value.Value if value.Value is not None else None
            if not _is_number(held):
                raise ServeError(
                    f"{name} holds {held!r}, not a number: give the node of a numeric variable"
                )
        for name, value in zip(names[2 * n_y :], values[2 * n_y :], strict=True):
            if value.Value.VariantType not in (ua.VariantType.Double, ua.VariantType.Float):
                raise ServeError(
                    f"{name} is of type {value.Value.VariantType.name}: the loop writes "
                    "real numbers, so the input node must be a Double or a Float"
                )
        for name, level in zip(names[2 * n_y :], access, strict=True):
            bits = level.Value.Value if level.Value is not None else 0
            if not level.StatusCode.is_good() or not bits & ua.AccessLevel.CurrentWrite.mask:
                raise ServeError(f"{name} is not writable by this user on the server")
        self._u_types = [v.Value.VariantType for v in values[2 * n_y :]]
        u_now = float(values[2 * n_y].Value.Value)
        return u_now if math.isfinite(u_now) else None

    async def read(self) -> Reading:
        """``y``, the set-point and the input the plant holds, in one request; or why
        there are none."""
        from asyncua import ua

        n_y = len(self.settings.y_nodes)
        try:
            values = await asyncio.wait_for(
                self.client.read_attributes(self.nodes), self.settings.read_timeout
            )
        except TimeoutError:
            return Reading(problem=self._lost_or("read_timeout"))
        except (ConnectionError, OSError, ua.UaError):
            return Reading(problem=self._lost_or("read_failed"))
        y, setpoint, u = (
            v.Value.Value if v.Value is not None and v.StatusCode.is_good() else None
            for v in values[: 2 * n_y + 1]
        )
        u = float(u) if _is_number(u) else None  # the input the plant holds
        if not all(v.StatusCode.is_good() for v in values[: 2 * n_y]):
            return Reading(problem="bad_status", u=u)
        if not (_is_number(y) and _is_number(setpoint)):
            return Reading(problem="not_a_number", u=u)
        return Reading(y=float(y), setpoint=float(setpoint), u=u)

    async def write(self, u: float) -> bool:
        from asyncua import ua

        n_y = len(self.settings.y_nodes)
        variants = [ua.Variant(u, t) for t in self._u_types]
        try:
            await asyncio.wait_for(
                self.client.write_values(self.nodes[2 * n_y :], variants),
                self.settings.read_timeout,
            )
        except (TimeoutError, ConnectionError, OSError, ua.UaError):
            return False
        return True

    def _lost_or(self, problem: str) -> str:
        state = getattr(self.client.uaclient, "state", None)
        connected = getattr(state, "name", "CONNECTED") == "CONNECTED"
        return problem if connected else "disconnected"

    async def close(self) -> None:
        try:
            await asyncio.wait_for(self.client.disconnect(), 2.0)
        except Exception:  # the server may be gone: nothing left to close
            log.debug("disconnect failed", exc_info=True)


def _first_certificate(der_chain: bytes) -> bytes:
    from cryptography import x509
    from cryptography.hazmat.primitives.serialization import Encoding

    return x509.load_der_x509_certificate(der_chain).public_bytes(Encoding.DER)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _connect_error(endpoint: str, error: Exception, with_user: bool) -> ServeError:
    name = type(error).__name__
    text = str(error).splitlines()[0] if str(error) else name
    if "No matching endpoints" in text:
        return ServeError(
            f"{endpoint} offers no endpoint without security: give the security it offers "
            "(security=sign_encrypt or security=sign, with a certificate)"
        )
    if "Certificate" in name or "SecurityChecks" in name or "SecurityPolicy" in name:
        return ServeError(
            f"the server at {endpoint} rejected this client's certificate ({name}): add "
            "security.certificate to the certificates the server trusts"
        )
    if "User" in name or "IdentityToken" in name:
        where = f"{USER_ENV}/{PASSWORD_ENV} or security.credentials_file"
        return ServeError(
            f"the server at {endpoint} refused the session's identity ({name}): "
            + (f"check {where}" if with_user else f"it needs a user: set {where}")
        )
    if isinstance(error, TimeoutError | OSError | ConnectionError):
        return ServeError(
            f"cannot reach {endpoint} ({text or name}): is the server running and the "
            "address right? (python -m procrl.plant_server serves a simulated plant)",
            code=1,
        )
    return ServeError(f"cannot open a session on {endpoint}: {name}: {text}", code=1)


def _cell(value: float | None) -> str:
    """The exact double: what was read from, or written to, the plant's Double nodes (a
    float32 actor output widened to a double shows 16-17 digits, and a replay of the log
    needs every one of them)."""
    return "" if value is None else repr(float(value))


class SampleLog:
    """``samples.csv`` (a row per sample, line-buffered: on disk as it is written) and
    the line a minute."""

    def __init__(self, path: Path, report_every: float) -> None:
        self.path = path
        self._file = path.open("w", newline="", buffering=1)
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._writer.writerow(COLUMNS)
        self.report_every = report_every
        self._window: Counter[str] = Counter()
        self.totals: Counter[str] = Counter()
        self._next_report = report_every
        self._events: set[str] = set()

    def write(
        self,
        sample: int,
        read_at: datetime,
        elapsed: float,
        reading: Reading,
        decision: Decision,
        written: bool,
    ) -> None:
        self._writer.writerow(
            [
                read_at.isoformat(timespec="milliseconds"),
                f"{elapsed:.3f}",
                sample,
                _cell(reading.y),
                _cell(reading.setpoint),
                _cell(decision.setpoint),
                _cell(decision.u_before),
                _cell(decision.u),
                int(written),
                decision.source,
                decision.status,
            ]
        )
        for counter in (self._window, self.totals):
            counter[decision.source] += 1
            counter["faults"] += decision.status not in ("ok", "resumed")
        self._note_events(sample, decision)
        if elapsed >= self._next_report:
            self._next_report += self.report_every
            print(self._report_line(sample, reading, decision), flush=True)
            self._window.clear()

    def _note_events(self, sample: int, decision: Decision) -> None:
        """Log each kind of fault when it starts and when it clears (not every sample)."""
        now = {e for e in decision.events if e != "resumed"}
        for event in sorted(now - self._events):
            log.warning("sample %d: %s (%s, u=%s)", sample, event, decision.source, decision.u)
        for event in sorted(self._events - now):
            log.warning("sample %d: %s cleared", sample, event)
        self._events = now

    def _report_line(self, sample: int, reading: Reading, decision: Decision) -> str:
        w = self._window
        values = (
            f"y {reading.y:.4g} sp {decision.setpoint:.4g}"
            if reading.y is not None and decision.setpoint is not None
            else "no reading"
        )
        u = "—" if decision.u is None else f"{decision.u:.4g}"
        return (
            f"{datetime.now().strftime('%H:%M:%S')} sample {sample}: {values} u {u} "
            f"({decision.source}) | since last line: rl {w['rl']}, pi {w['pi']}, "
            f"hold {w['hold']}, faulty samples {w['faults']}"
        )

    def close(self) -> None:
        self._file.close()


async def serve(
    settings: ServeSettings,
    controller: OnnxController,
    run_dir: Path,
    stop: asyncio.Event | None = None,
) -> Counter[str]:
    """Run the loop until ``settings.steps`` samples or ``stop``; returns the counts of
    sources and faulty samples."""
    stop = stop or asyncio.Event()
    stop_on_signals(stop)
    plant = Plant(settings)
    await plant.connect()
    try:
        u_start = await plant.check_nodes()
        supervisor = Supervisor(
            controller,
            y_range=settings.y_range,
            setpoint_range=settings.setpoint_range,
            trained_range=settings.trained_range,
            fallback=settings.fallback,
            pi=controller.tuned_pi(),
            u_start=u_start,
            start=settings.start,
        )
        samples = SampleLog(run_dir / SAMPLES_FILE, settings.report_every)
        log.info(
            "serving %s: y %s, setpoint %s, u %s every %g s; log %s",
            settings.endpoint,
            settings.y_nodes,
            settings.setpoint_nodes,
            settings.u_nodes,
            settings.period,
            samples.path,
        )
        try:
            await _run(settings, plant, supervisor, samples, stop)
        finally:
            samples.close()
        if settings.safe_u is not None:
            written = await _write_for(plant, settings.safe_u, SAFE_U_TRIES_S)
            log.warning(
                "loop ended: u = safe_u = %g %s",
                settings.safe_u,
                "written" if written else f"NOT written (tried for {SAFE_U_TRIES_S:g} s)",
            )
            if not written:
                raise ServeError(
                    f"the loop ended but safe_u={settings.safe_u:g} could not be written "
                    f"in {SAFE_U_TRIES_S:g} s: the plant holds its last input",
                    code=3,
                )
        else:
            log.info("loop ended: u left at %s", supervisor.u_applied)
        return samples.totals
    finally:
        await plant.close()


async def _write_for(plant: Plant, u: float, seconds: float) -> bool:
    """Write ``u`` until it lands or ``seconds`` pass (the connection may be coming back)."""
    deadline = asyncio.get_running_loop().time() + seconds
    while not await plant.write(u):
        if asyncio.get_running_loop().time() > deadline:
            return False
        await asyncio.sleep(0.2)
    return True


async def _run(
    settings: ServeSettings,
    plant: Plant,
    supervisor: Supervisor,
    samples: SampleLog,
    stop: asyncio.Event,
) -> None:
    loop = asyncio.get_running_loop()
    start = tick = loop.time()
    sample = 0
    while settings.steps is None or sample < settings.steps:
        if stop.is_set():  # a signal during the start: not one more write
            log.warning("stopped by a signal before sample %d", sample)
            return
        read_at, elapsed = datetime.now(UTC), loop.time() - start
        reading = await plant.read()
        decision = supervisor.decide(reading)
        # the held input is written again after a bad value (the plant may have lost
        # it, e.g. a restarted server), not while the connection itself is in trouble
        written = False
        if decision.u is not None and reading.problem not in UNREACHABLE:
            written = await plant.write(decision.u)
            supervisor.applied(written)
        samples.write(sample, read_at, elapsed, reading, decision, written)
        sample += 1
        tick += settings.period
        if loop.time() > tick:  # overran: the next sample at the next tick, on the clock
            skipped = math.ceil((loop.time() - tick) / settings.period)
            log.warning("sample %d overran the period: %d tick(s) skipped", sample - 1, skipped)
            tick += skipped * settings.period
        try:
            await asyncio.wait_for(stop.wait(), max(0.0, tick - loop.time()))
            log.warning("stopped by a signal after sample %d", sample - 1)
            return
        except TimeoutError:
            pass


def _forget_unstarted(run_dir: Path, handler: logging.Handler) -> None:
    """A loop that never sampled leaves no run folder (its one line is on the console)."""
    for name in (PROG, "asyncua"):
        logging.getLogger(name).removeHandler(handler)
    handler.close()
    remove_unused_run_dir(run_dir, {HYDRA_DIR, LOG_FILE})


def _setup_logging(run_dir: Path) -> logging.Handler:
    handler = logging.FileHandler(run_dir / LOG_FILE)
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    handler.setLevel(logging.INFO)
    logging.getLogger(PROG).addHandler(handler)
    logging.getLogger(PROG).setLevel(logging.INFO)
    # asyncua reports every reconnect attempt and teardown error: the log file's business
    library = logging.getLogger("asyncua")
    library.addHandler(handler)
    library.setLevel(logging.WARNING)
    library.propagate = False
    # a request that timed out here and is answered later: our timeout already counted it
    logging.getLogger("asyncua.client.ua_client.UASocketProtocol").setLevel(logging.ERROR)
    return handler


def _interrupted(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt  # SIGTERM as SIGINT before the loop takes over the signals


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="serve")
def main(cfg: DictConfig) -> None:
    """Hydra entry point of the loop."""
    from hydra.core.hydra_config import HydraConfig

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    signal.signal(signal.SIGTERM, _interrupted)  # until the loop's own handlers
    try:
        if OmegaConf.is_missing(cfg, "run"):
            raise ServeError(
                "run=<run dir or .onnx file> is required: export the run first "
                "(python -m procrl.export run=<run dir>)"
            )
        controller = load_controller(str(cfg.run))
        settings = ServeSettings.from_config(cfg, controller)
    except (ServeError, OpcUaSettingsError, OmegaConfBaseException) as error:
        remove_unused_run_dir(run_dir, {HYDRA_DIR})  # nothing happened: no folder left
        print(f"{PROG}: {error}", file=sys.stderr)
        sys.exit(getattr(error, "code", 2))
    except KeyboardInterrupt:
        remove_unused_run_dir(run_dir, {HYDRA_DIR})
        print(f"{PROG}: stopped before connecting; nothing written", file=sys.stderr)
        sys.exit(0)
    handler = _setup_logging(run_dir)
    try:
        totals = asyncio.run(serve(settings, controller, run_dir))
    except KeyboardInterrupt:  # a signal while connecting: nothing was written
        _forget_unstarted(run_dir, handler)
        print(f"{PROG}: stopped while connecting; nothing written", file=sys.stderr)
        sys.exit(0)
    except (ServeError, OpcUaSettingsError) as error:
        log.propagate = False  # a loop that ran keeps why it stopped in serve.log; the
        log.error("%s", error)  # console gets the one line below
        _forget_unstarted(run_dir, handler)
        print(f"{PROG}: {error}", file=sys.stderr)
        sys.exit(getattr(error, "code", 2))
    print(
        f"{PROG}: {sum(totals[s] for s in ('rl', 'pi', 'hold'))} samples (rl {totals['rl']}, "
        f"pi {totals['pi']}, hold {totals['hold']}, faulty {totals['faults']}); "
        f"log: {run_dir / SAMPLES_FILE}"
    )


def unquoted_node_id(args: Sequence[str]) -> str | None:
    """The message for ``nodes.y=ns=2;s=y`` (hydra needs the node id quoted)."""
    for arg in args:
        key, _, value = arg.partition("=")
        if key.startswith("nodes.") and "=" in value and value[:1] not in ("'", '"', "["):
            return (
                f"{arg}: quote the node id for hydra, quotes included on the shell: "
                f"\"{key}='{value}'\""
            )
    return None


def cli(args: Sequence[str] | None = None) -> None:
    """``python -m procrl.serve``: refuses secrets, unquoted node ids and mistyped keys,
    then hydra."""
    args = list(sys.argv[1:] if args is None else args)
    check_command_line(PROG, "serve", args, unquoted_node_id)
    main()
