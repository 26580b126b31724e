"""A plant over OPC UA, for benches and tests: ``procrl-plant-server
model=<run dir or controller.onnx> endpoint=opc.tcp://HOST:PORT/PATH period=<s>``
(hydra config ``plant_server``).

It serves a :class:`~procrl_runtime.plant_settings.Plant` as OPC UA variables in the
namespace ``urn:procrl:plant`` (index 2). A plant of one loop has ``ns=2;s=y`` (the
measured output, read-only), ``ns=2;s=setpoint`` and ``ns=2;s=u`` (writable); a plant
of several outputs or inputs, or an ODE plant, one variable per signal named by the
plant: ``ns=2;s=<output>`` for each measured output (read-only; the Wood–Berry
column's ``xD``, ``xB``; the reactor's ``Ca`` and ``T``), ``ns=2;s=setpoint.<output>``
for each tracked output and ``ns=2;s=<input>`` for each input (writable).
``ns=2;s=sample`` is the plant's sample counter. Every ``period`` seconds of wall time
it applies the inputs the input nodes hold for one sample of the plant, so a short
``period`` runs faster than real time.

This command serves the plant a controller was trained on, from the model its file
records (:class:`~procrl_runtime.model_plant.ModelPlant`, numpy); procrl's
``python -m procrl.plant_server plant=<config>`` serves any procrl plant config through
the same server (:func:`run`). ``faults`` inject what a real installation does now
and then: a sensor value (``y: .nan`` or an absurd number) for some samples, or a
server that stops answering for some seconds (``stall``). The server is asyncua's,
with its security policies and certificate validation.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import socket
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import hydra
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from procrl_runtime.files import CONF_DIR
from procrl_runtime.model_plant import ModelPlant, ModelPlantError
from procrl_runtime.opcua import (
    NAMESPACE,
    NONE_WARNING,
    OpcUaSettingsError,
    Security,
    check_command_line,
    check_endpoint,
    same_secret,
    stop_on_signals,
)
from procrl_runtime.plant_settings import Plant, PlantServerError, check, initial_setpoints

PROG = "procrl-plant-server"
VARIABLES = ("y", "setpoint", "u", "sample")  # the nodes of a plant of one loop
SAMPLE = "sample"


async def serve_plant(cfg: DictConfig, plant: Plant, stop: asyncio.Event | None = None) -> None:
    """Serve ``plant`` with the settings of ``cfg`` until ``cfg.steps`` samples or ``stop``."""
    from asyncua import Server, ua

    stop = stop or asyncio.Event()
    faults, security, user, changes = check(cfg)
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
        f"{PROG}: serving {plant.description} at {cfg.endpoint} every {cfg.period:g} s "
        f"({security.policy}{'' if not security.secure else ' ' + security.mode}); "
        f"for procrl-serve: {ids}",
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


def _serve_arguments(identifiers: dict[str, list[str]], names, index: int) -> str:
    """The ``nodes.*`` arguments of ``procrl-serve`` for these variables."""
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


def run(
    cfg: DictConfig,
    build: Callable[[DictConfig], Plant],
    errors: tuple[type[Exception], ...] = (),
) -> None:
    """Check ``cfg``, build the plant with ``build(cfg)`` and serve it; a bad setting (or
    one of ``errors``, the plant's own) ends the command with one line and exit 2."""
    for handler in logging.getLogger().handlers:  # hydra's console handler
        handler.addFilter(_one_line)
    try:
        check(cfg)  # a bad setting is reported before the plant is built
        _check_port(str(cfg.endpoint))
        try:
            plant = build(cfg)
            asyncio.run(serve_plant(cfg, plant))
        except errors as error:
            raise PlantServerError(str(error)) from None
    except (PlantServerError, OpcUaSettingsError, OmegaConfBaseException) as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        sys.exit(2)


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="plant_server")
def main(cfg: DictConfig) -> None:
    """Hydra entry point of the runtime's plant server: the plant a controller records."""
    run(cfg, lambda cfg: ModelPlant.from_config(cfg), (ModelPlantError,))


def _procrl_plant(args: Sequence[str]) -> str | None:
    """One line for a procrl plant config given to the runtime's server (it serves
    the plant a controller records)."""
    for arg in args:
        key = arg.partition("=")[0]
        if key.lstrip("+~") == "plant" or key.startswith("plant."):
            return (
                f"{arg}: this server serves the plant a controller records, "
                "model=<run dir or controller.onnx>; a procrl plant config is served by "
                f"python -m procrl.plant_server {arg} (procrl installed)"
            )
    return None


def cli(args: Sequence[str] | None = None) -> None:
    """``procrl-plant-server``: refuses secrets and mistyped keys, then hydra."""
    given = list(sys.argv[1:] if args is None else args)
    check_command_line(PROG, "plant_server", given, _procrl_plant)
    main()


if __name__ == "__main__":
    cli()
