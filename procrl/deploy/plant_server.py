"""A simulated plant over OPC UA, for demos and tests: ``python -m procrl.plant_server``.

``python -m procrl.plant_server [plant overrides] endpoint=opc.tcp://HOST:PORT/PATH
period=<s>`` (hydra config ``plant_server``) serves any procrl plant config as OPC UA
variables in the namespace ``urn:procrl:plant`` (index 2). A plant of one loop has
``ns=2;s=y`` (the measured output, read-only), ``ns=2;s=setpoint`` and ``ns=2;s=u``
(writable); a plant of several outputs or inputs, or an ODE plant, one variable per
signal named by the plant: ``ns=2;s=<output>`` for each measured output (read-only;
the Wood–Berry column's ``xD``, ``xB``; the reactor's ``Ca`` and ``T``),
``ns=2;s=setpoint.<output>`` for each tracked output and ``ns=2;s=<input>`` for each
input (writable). ``ns=2;s=sample`` is the plant's sample counter. Every ``period``
seconds of wall time it applies the inputs the input nodes hold for one sample of the
plant (``dt`` of simulated time), so ``period`` below ``dt`` runs faster than real time.

The plant is procrl's own process env (:func:`procrl.plant.env.make_process`, the one
training steps), with its measurement noise and step disturbances on the outputs and
the inputs. ``faults``
inject what a real installation does now and then: a sensor value (``y: .nan`` or an
absurd number) for some samples, or a server that stops answering for some seconds
(``stall``). The server is asyncua's, with its security policies and certificate
validation.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from procrl.deploy.opcua import (
    NAMESPACE,
    NONE_WARNING,
    OpcUaSettingsError,
    Security,
    check_command_line,
    check_endpoint,
    credentials,
    same_secret,
    stop_on_signals,
)
from procrl.files import CONF_DIR

PROG = "procrl.plant_server"
VARIABLES = ("y", "setpoint", "u", "sample")  # the nodes of a plant of one loop
SAMPLE = "sample"


class PlantServerError(ValueError):
    """A plant server request that cannot be carried out (bad setting)."""


@dataclass(frozen=True)
class Fault:
    """From sample ``at`` on: ``y`` published instead of the output for ``samples``
    samples, or the server frozen for ``stall`` seconds (no answer to anyone)."""

    at: int
    samples: int = 1
    y: float | None = None
    stall: float | None = None

    @classmethod
    def from_config(cls, index: int, node: Any) -> Fault:
        where = f"faults[{index}]"
        if not isinstance(node, dict) or "at" not in node:
            raise PlantServerError(
                f"{where}={node!r}: write {{at: <sample>, y: .nan}} or {{at: <sample>, stall: <s>}}"
            )
        unknown = set(node) - {"at", "samples", "y", "stall"}
        if unknown:
            raise PlantServerError(
                f"{where} has unknown keys {sorted(unknown)}: at, samples, y, stall"
            )
        at, samples = node["at"], node.get("samples", 1)
        for name, value in (("at", at), ("samples", samples)):
            if isinstance(value, bool) or not isinstance(value, int) or value < (name == "samples"):
                raise PlantServerError(
                    f"{where}.{name}={value!r} must be a whole number >= {int(name == 'samples')}"
                )
        y, stall = node.get("y"), node.get("stall")
        if (y is None) == (stall is None):
            raise PlantServerError(
                f"{where} needs exactly one of y (a value to publish) or stall (seconds)"
            )
        if y is not None:
            if isinstance(y, str):  # YAML's .nan, as hydra's override grammar passes it
                y = y.lower().lstrip(".")
            try:
                y = float(y)
            except (TypeError, ValueError):
                raise PlantServerError(f"{where}.y={y!r} must be a number or nan") from None
        if stall is not None and (
            isinstance(stall, bool) or not isinstance(stall, int | float) or stall <= 0
        ):
            raise PlantServerError(f"{where}.stall={stall!r} must be > 0 [seconds]")
        return cls(at=at, samples=samples, y=y, stall=None if stall is None else float(stall))


class SimulatedPlant:
    """The plant env stepped one sample per call, with the configured faults.

    ``y`` is the measured output (a number) of a plant of one loop; of several, or of
    an ODE plant, ``measured`` holds every measured output (the tracked ones, then those
    without a set-point) and ``u`` every input. A plant with an operating point (an
    identified one) is served in its units: ``y`` and ``u`` are the PV and the OP, its
    model steps their deviations.
    """

    def __init__(self, cfg: DictConfig) -> None:
        import torch

        from procrl.plant.build import make_operating_point, make_plant
        from procrl.plant.disturbances import Disturbances
        from procrl.plant.env import make_process
        from procrl.plant.setpoints import PiecewiseConstantSetpoints

        torch.set_num_threads(1)
        self.spec = make_plant(cfg.plant)
        self.n_aux = int(getattr(self.spec, "n_aux", 0))
        self.n_u = int(getattr(self.spec, "n_u", 1))  # a SISO PlantSpec has one of each
        self.vector = getattr(self.spec, "n_y", 1) > 1 or self.n_u > 1 or self.n_aux > 0
        self.env = make_process(
            self.spec,
            PiecewiseConstantSetpoints(0.0, 0.0),  # the set-point is the OPC UA node's
            horizon=1,
            disturbances=Disturbances(
                noise_std=cfg.noise_std,
                output_step=cfg.disturbance.size,
                output_step_time=int(cfg.disturbance.time),
                input_step=cfg.input_disturbance.size,
                input_step_time=int(cfg.input_disturbance.time),
            ),
            seed=int(cfg.seed),
        )
        self.state = self.env.reset()
        point = None if self.vector else make_operating_point(cfg.plant)
        self._y0, self._u0 = (point.y, point.u) if point is not None else (0.0, 0.0)
        u0 = getattr(self.spec, "u0", None)  # an ODE plant starts at rest at u0
        self.u = [float(v) for v in u0] if u0 is not None else [self._u0] * self.n_u
        self.u_min = [v + self._u0 for v in _per_input(self.spec.u_min, self.n_u)]
        self.u_max = [v + self._u0 for v in _per_input(self.spec.u_max, self.n_u)]

    @property
    def names(self) -> dict[str, list[str]]:
        """The node names of the outputs (``y``: tracked, ``y_aux``: measured without a
        set-point) and of the inputs (``u``)."""
        if not self.vector:
            return {"y": ["y"], "y_aux": [], "u": ["u"]}
        return {
            "y": list(self.spec.y_names),
            "y_aux": list(getattr(self.spec, "aux_names", ())),
            "u": list(self.spec.u_names),
        }

    @property
    def y(self) -> float:
        return float(self.state["y"][0]) + self._y0

    @property
    def measured(self) -> list[float]:
        """Every measured output: the tracked ones, then those without a set-point."""
        values = [v + self._y0 for v in self.state["y"].tolist()]
        if self.n_aux:
            values += self.state["y_aux"].tolist()
        return [float(v) for v in values]

    @property
    def y_start(self) -> list[float]:
        """The tracked outputs now (the start, before any step)."""
        return [float(v) + self._y0 for v in self.state["y"].tolist()]

    @property
    def sample(self) -> int:
        return int(self.state["t"][0])

    def step(self, u: Sequence[float]) -> list[float]:
        """One sample with the inputs ``u`` (clipped to the bounds); the measured outputs."""
        import torch

        self.u = [
            min(max(float(v), low), high)
            for v, low, high in zip(u, self.u_min, self.u_max, strict=True)
        ]
        self.state.set("action", torch.tensor([v - self._u0 for v in self.u]))
        self.state = self.env.step(self.state)["next"]
        return self.measured


def _per_input(value: Any, n_u: int) -> list[float]:
    if isinstance(value, int | float):
        return [float(value)] * n_u
    return [float(v) for v in value]


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise PlantServerError(f"{name}={value!r} must be a finite number")
    return float(value)


def _whole(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise PlantServerError(f"{name}={value!r} must be a whole number >= {low}")
    return value


def check(
    cfg: DictConfig,
) -> tuple[list[Fault], Security, tuple[str, str] | None, list[tuple[int, list[float]]]]:
    """Every setting but the plant's own (``procrl.rl.pipeline.make_plant`` checks those),
    before anything is built: the faults, the security and its credentials, the
    set-point changes."""
    listed = OmegaConf.to_container(cfg.faults) if OmegaConf.is_list(cfg.faults) else None
    if listed is None:
        raise PlantServerError(
            f"faults={cfg.faults!r} must be a list, e.g. '[{{at: 60, y: .nan}}]'"
        )
    faults = [Fault.from_config(i, f) for i, f in enumerate(listed)]
    if not _finite("period", cfg.period) > 0:
        raise PlantServerError(f"period={cfg.period!r} must be > 0 [seconds]")
    check_endpoint(str(cfg.endpoint))
    for name in ("disturbance.size", "input_disturbance.size"):
        _finite(name, OmegaConf.select(cfg, name))
    initial = cfg.initial_setpoint
    for value in OmegaConf.to_container(initial) if OmegaConf.is_list(initial) else [initial]:
        if value is not None:
            _finite("initial_setpoint", value)
    if _finite("noise_std", cfg.noise_std) < 0:
        raise PlantServerError(f"noise_std={cfg.noise_std} must be >= 0")
    for name in ("disturbance.time", "input_disturbance.time", "seed"):
        _whole(name, OmegaConf.select(cfg, name), 0)
    if cfg.steps is not None:
        _whole("steps", cfg.steps, 1)
    if not isinstance(cfg.wait_for_client, bool):
        raise PlantServerError(f"wait_for_client={cfg.wait_for_client!r} must be true or false")
    changes = setpoint_changes(cfg)
    security = Security.from_config(OmegaConf.to_container(cfg.security, resolve=True))
    return faults, security, credentials(security), changes


def setpoint_changes(cfg: DictConfig) -> list[tuple[int, list[float]]]:
    """``setpoint_changes``: ``(sample, values)`` in time order, the set-point nodes
    written by the server at those samples (an operator on a test bench)."""
    node = cfg.get("setpoint_changes", [])
    listed = OmegaConf.to_container(node) if OmegaConf.is_list(node) else None
    if listed is None:
        raise PlantServerError(
            f"setpoint_changes={node!r} must be a list, e.g. '[{{at: 50, value: 3}}]'"
        )
    changes = []
    for index, change in enumerate(listed):
        where = f"setpoint_changes[{index}]"
        if not isinstance(change, dict) or set(change) != {"at", "value"}:
            raise PlantServerError(f"{where}={change!r}: write {{at: <sample>, value: <number>}}")
        _whole(f"{where}.at", change["at"], 0)
        values = change["value"] if isinstance(change["value"], list) else [change["value"]]
        changes.append((change["at"], [_finite(f"{where}.value", v) for v in values]))
    return sorted(changes, key=lambda change: change[0])


async def serve_plant(cfg: DictConfig, stop: asyncio.Event | None = None) -> None:
    """Serve the plant until ``cfg.steps`` samples or ``stop``."""
    from asyncua import Server, ua

    stop = stop or asyncio.Event()
    faults, security, user, changes = check(cfg)
    plant = SimulatedPlant(cfg)
    server = Server(user_manager=_OneUser(*user) if user else None)
    await server.init()
    server.set_endpoint(str(cfg.endpoint))
    server.set_server_name("procrl simulated plant")
    await _secure(server, security, user is not None)
    index = await server.register_namespace(NAMESPACE)
    folder = await server.nodes.objects.add_object(ua.NodeId("plant", index), "plant")
    names = plant.names
    identifiers = node_names(names, plant.vector)
    setpoints = initial_setpoints(cfg.initial_setpoint, plant)
    start_values = {"measured": plant.measured, "setpoint": setpoints, "u": plant.u}
    nodes: dict[str, list[Any]] = {group: [] for group in identifiers}
    for group, ids in identifiers.items():
        for name, value in zip(ids, start_values[group], strict=True):
            node = await folder.add_variable(
                ua.NodeId(name, index), name, ua.Variant(value, ua.VariantType.Double)
            )
            nodes[group].append(node)
            if group != "measured":
                await node.set_writable()
    for at, values in changes:
        if len(values) not in (1, len(nodes["setpoint"])):
            raise PlantServerError(
                f"setpoint_changes at {at}: {len(values)} values for "
                f"{len(nodes['setpoint'])} tracked outputs: give one, or one per output"
            )
    nodes[SAMPLE] = await folder.add_variable(
        ua.NodeId(SAMPLE, index), SAMPLE, ua.Variant(0, ua.VariantType.Int64)
    )
    stop_on_signals(stop)
    try:
        await server.start()
    except OSError as error:
        raise PlantServerError(
            f"endpoint={cfg.endpoint}: cannot listen there ({error.strerror or error}): "
            "is another server on that port?"
        ) from None
    ids = _serve_arguments(identifiers, names, index)
    print(
        f"{PROG}: serving {_describe(plant)} at {cfg.endpoint} every {cfg.period:g} s "
        f"({security.policy}{'' if not security.secure else ' ' + security.mode}); "
        f"for procrl.serve: {ids}",
        flush=True,
    )
    if cfg.wait_for_client:
        await _first_input(server, nodes["u"], stop)
    try:
        await _step_forever(cfg, plant, nodes, (faults, changes), cfg.period, stop)
    finally:
        # asyncua's stop waits for its clients' sessions to time out (seconds): the
        # process ends anyway, which closes every connection at once
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(server.stop(), 1.0)


async def _first_input(server: Any, u_nodes: list[Any], stop: asyncio.Event) -> None:
    """Wait until a client writes an input (or ``stop``): the plant's clock starts then."""
    from asyncua.common.callback import CallbackType

    written = asyncio.Event()

    inputs = {node.nodeid for node in u_nodes}

    async def on_write(event: Any, _dispatcher: Any) -> None:
        if any(w.NodeId in inputs for w in event.request_params.NodesToWrite):
            written.set()

    server.subscribe_server_callback(CallbackType.PostWrite, on_write)
    print(f"{PROG}: waiting for the first write to u", flush=True)
    waiters = [asyncio.ensure_future(e.wait()) for e in (written, stop)]
    await asyncio.wait(waiters, return_when=asyncio.FIRST_COMPLETED)
    for waiter in waiters:
        waiter.cancel()
    server.unsubscribe_server_callback(CallbackType.PostWrite, on_write)


async def _step_forever(cfg, plant, nodes, events, period, stop) -> None:
    from asyncua import ua

    faults, changes = events
    loop = asyncio.get_running_loop()
    tick, count = loop.time(), 0
    warned = False
    while cfg.steps is None or count < cfg.steps:
        # one sample per period on the clock; after a stall (or an overloaded machine)
        # the plant goes on from now instead of racing through the samples it missed
        tick = max(tick + period, loop.time())
        try:
            await asyncio.wait_for(stop.wait(), max(0.0, tick - loop.time()))
            return
        except TimeoutError:
            pass
        u = [await node.read_value() for node in nodes["u"]]
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in u):
            if not warned:
                shown = u[0] if len(u) == 1 else u
                kept = plant.u[0] if len(u) == 1 else plant.u
                print(
                    f"{PROG}: u={shown!r} is not a finite number: the plant keeps u={kept}",
                    file=sys.stderr,
                )
                warned = True
            u = plant.u
        measured = plant.step(u)
        count += 1
        for fault in faults:
            if fault.at <= plant.sample < fault.at + fault.samples:
                if fault.y is not None:  # every measured output reads the faulty value
                    measured = [fault.y] * len(measured)
                elif fault.stall is not None and plant.sample == fault.at:
                    time.sleep(fault.stall)  # blocks the server's loop: nobody is answered
        for at, values in changes:
            if at == plant.sample:  # the operator moves the set-point(s)
                values = values if len(values) > 1 else values * len(nodes["setpoint"])
                for node, value in zip(nodes["setpoint"], values, strict=True):
                    await node.write_value(ua.Variant(value, ua.VariantType.Double))
        for node, value in zip(nodes["measured"], measured, strict=True):
            await node.write_value(ua.Variant(value, ua.VariantType.Double))
        await nodes[SAMPLE].write_value(ua.Variant(plant.sample, ua.VariantType.Int64))


async def _secure(server: Any, security: Security, with_user: bool) -> None:
    from asyncua import ua

    if not security.secure:
        print(f"{PROG}: warning: {NONE_WARNING}", file=sys.stderr)
        server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
    else:
        policy = getattr(ua.SecurityPolicyType, f"Basic256Sha256_{security.mode}")
        server.set_security_policy([policy])
        await server.load_certificate(security.certificate)
        await server.load_private_key(security.private_key)
        uri = security.application_uri()
        if uri:
            await server.set_application_uri(uri)
        if security.trusted is not None:
            from pathlib import Path

            from asyncua.crypto.truststore import TrustStore
            from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions

            store = TrustStore([Path(security.trusted)], [])
            await store.load()
            options = (
                CertificateValidatorOptions.TRUSTED_VALIDATION
                | CertificateValidatorOptions.PEER_CLIENT
            )
            server.set_certificate_validator(CertificateValidator(options, store))
    tokens = [ua.UserNameIdentityToken] if with_user else [ua.AnonymousIdentityToken]
    server.set_identity_tokens(tokens)


class _OneUser:
    """asyncua user manager that admits one user name and password (constant time)."""

    def __init__(self, user: str, password: str) -> None:
        self._user, self._password = user, password

    def get_user(self, iserver, username=None, password=None, certificate=None):
        from asyncua.crypto.permission_rules import User, UserRole

        if username == self._user and same_secret(password, self._password):
            return User(role=UserRole.User, name=username)
        return None


def node_names(names: dict[str, list[str]], vector: bool) -> dict[str, list[str]]:
    """The string ids of the served variables: ``measured`` (read-only), ``setpoint``
    and ``u`` (writable); ``y``, ``setpoint``, ``u`` for a plant of one loop."""
    if not vector:
        return {"measured": ["y"], "setpoint": ["setpoint"], "u": ["u"]}
    ids = {
        "measured": names["y"] + names["y_aux"],
        "setpoint": [f"setpoint.{n}" for n in names["y"]],
        "u": list(names["u"]),
    }
    every = [n for group in ids.values() for n in group] + [SAMPLE]
    repeated = sorted({n for n in every if every.count(n) > 1})
    if repeated:
        raise PlantServerError(
            f"the plant's signal names {repeated} name two variables (or the sample "
            "counter): give its outputs and inputs distinct names"
        )
    return ids


def initial_setpoints(value: Any, plant: SimulatedPlant) -> list[float]:
    """The set-point nodes' values at start: ``initial_setpoint`` (a number for every
    tracked output, or a list of one each), null: the outputs at the start."""
    if OmegaConf.is_list(value):
        value = OmegaConf.to_container(value)
    n_y = len(plant.names["y"])
    if value is None:
        return plant.y_start
    values = list(value) if isinstance(value, list) else [value] * n_y
    if len(values) != n_y or any(v is None for v in values):
        raise PlantServerError(
            f"initial_setpoint={value!r}: give a number, or one per tracked output "
            f"({n_y}: {', '.join(plant.names['y'])})"
        )
    return [float(v) for v in values]


def _serve_arguments(identifiers: dict[str, list[str]], names, index: int) -> str:
    """The ``nodes.*`` arguments of ``procrl.serve`` for these variables."""
    groups = {
        "y": identifiers["measured"][: len(names["y"])],
        "setpoint": identifiers["setpoint"],
        "u": identifiers["u"],
        "y_aux": identifiers["measured"][len(names["y"]) :],
    }
    words = []
    for key, ids in groups.items():
        if not ids:
            continue
        quoted = [f"'ns={index};s={i}'" for i in ids]
        value = quoted[0] if len(ids) == 1 and key != "y_aux" else "[" + ",".join(quoted) + "]"
        words.append(f'"nodes.{key}={value}"')
    return " ".join(words)


def _describe(plant: SimulatedPlant) -> str:
    spec = plant.spec
    if not plant.vector:
        bounds = f"u in [{plant.u_min[0]:g}, {plant.u_max[0]:g}]"  # the plant's units
        return f"G(z) = {list(spec.num)} / {list(spec.den)} (dt {spec.period:g}, {bounds})"
    names = plant.names
    inputs = ", ".join(
        f"{n} in [{low:g}, {high:g}]"
        for n, low, high in zip(names["u"], plant.u_min, plant.u_max, strict=True)
    )
    measured = ", ".join(names["y"] + names["y_aux"])
    return f"a {type(spec).__name__} (outputs {measured}; inputs {inputs}; sample {spec.period:g})"


def _check_port(endpoint: str) -> None:
    """A port another server holds, named before the plant is built."""
    try:
        socket.create_server(check_endpoint(endpoint)).close()
    except OSError as error:
        raise PlantServerError(
            f"endpoint={endpoint}: cannot listen there ({error.strerror or error}): "
            "is another server on that port?"
        ) from None


def _one_line(record: logging.LogRecord) -> bool:
    """asyncua's console messages without their tracebacks (a refused client, a lost
    connection are events of a demo server, not crashes)."""
    if record.name.startswith("asyncua"):
        record.exc_info, record.exc_text = None, None
    return True


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="plant_server")
def main(cfg: DictConfig) -> None:
    """Hydra entry point of the plant server."""
    for handler in logging.getLogger().handlers:  # hydra's console handler
        handler.addFilter(_one_line)
    try:
        check(cfg)  # a bad setting is reported before torch is imported (seconds)
        _check_port(str(cfg.endpoint))
        from procrl.config import ConfigError

        try:
            asyncio.run(serve_plant(cfg))
        except ConfigError as error:
            raise PlantServerError(str(error)) from None
    except (PlantServerError, OpcUaSettingsError, OmegaConfBaseException) as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        sys.exit(2)


def cli(args: Sequence[str] | None = None) -> None:
    """``python -m procrl.plant_server``: refuses secrets and mistyped keys, then hydra."""
    check_command_line(PROG, "plant_server", list(sys.argv[1:] if args is None else args))
    main()
