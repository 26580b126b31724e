"""The OPC UA side of ``procrl-serve``: one asyncua client, the plant's nodes, and the
read and the write of one sample, each bounded by a timeout; with the errors that end
the loop and the reasons a sample has no reading."""

from __future__ import annotations

import asyncio
import logging
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from procrl_runtime.opcua import (
    ANY_SERVER,
    NONE_WARNING,
    PASSWORD_ENV,
    USER_ENV,
    certificate_der,
    credentials,
    fingerprint,
)
from procrl_runtime.supervisor import (
    Reading,
)

if TYPE_CHECKING:
    from procrl_runtime.loop_settings import ServeSettings

CONNECT_TIMEOUT_S = 10.0
UNREACHABLE = ("read_timeout", "read_failed", "disconnected")  # Reading.problem values
PROG = "procrl-serve"  # the command: the client's name on the server, and its logger's
log = logging.getLogger(PROG)


class ServeError(Exception):
    """The loop cannot start or end as asked; ``code`` is the exit status (1: the server
    unreachable, 2: bad input, 3: safe_u not written)."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


class PlantClient:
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
        ids += settings.y_aux_nodes
        names = (
            [f"nodes.y={i}" for i in settings.y_nodes]
            + [f"nodes.setpoint={i}" for i in settings.setpoint_nodes]
            + [f"nodes.u={i}" for i in settings.u_nodes]
            + [f"nodes.y_aux={i}" for i in settings.y_aux_nodes]
        )
        self.nodes = [self.client.get_node(i) for i in ids]
        n_y, n_u = len(settings.y_nodes), len(settings.u_nodes)
        self._inputs = slice(2 * n_y, 2 * n_y + n_u)  # the nodes the loop writes
        try:
            values = await asyncio.wait_for(
                self.client.read_attributes(self.nodes), CONNECT_TIMEOUT_S
            )
            access = await asyncio.wait_for(
                self.client.read_attributes(
                    self.nodes[self._inputs], ua.AttributeIds.UserAccessLevel
                ),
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
        for name, value in zip(names[self._inputs], values[self._inputs], strict=True):
            if value.Value.VariantType not in (ua.VariantType.Double, ua.VariantType.Float):
                raise ServeError(
                    f"{name} is of type {value.Value.VariantType.name}: the loop writes "
                    "real numbers, so the input node must be a Double or a Float"
                )
        for name, level in zip(names[self._inputs], access, strict=True):
            bits = level.Value.Value if level.Value is not None else 0
            if not level.StatusCode.is_good() or not bits & ua.AccessLevel.CurrentWrite.mask:
                raise ServeError(f"{name} is not writable by this user on the server")
        self._u_types = [v.Value.VariantType for v in values[self._inputs]]
        u_now = [float(v.Value.Value) for v in values[self._inputs]]
        if not all(math.isfinite(v) for v in u_now):
            return None
        return u_now[0] if self.settings.signals is None else np.array(u_now)

    async def read(self) -> Reading:
        """``y``, the set-point, the input the plant holds (and the extra measurements),
        in one request; or why there are none."""
        from asyncua import ua

        try:
            values = await asyncio.wait_for(
                self.client.read_attributes(self.nodes), self.settings.read_timeout
            )
        except TimeoutError:
            return Reading(problem=self._lost_or("read_timeout"))
        except (ConnectionError, OSError, ua.UaError):
            return Reading(problem=self._lost_or("read_failed"))
        held = [
            v.Value.Value if v.Value is not None and v.StatusCode.is_good() else None
            for v in values
        ]
        inputs = held[self._inputs]
        u = None  # the input(s) the plant holds
        if all(_is_number(v) for v in inputs):
            u = float(inputs[0]) if self.settings.signals is None else np.array(inputs, float)
        measured = [
            v for i, v in enumerate(values) if i < self._inputs.start or i >= self._inputs.stop
        ]
        if not all(v.StatusCode.is_good() for v in measured):
            return Reading(problem="bad_status", u=u)
        numbers = [
            v for i, v in enumerate(held) if i < self._inputs.start or i >= self._inputs.stop
        ]
        if not all(_is_number(v) for v in numbers):
            return Reading(problem="not_a_number", u=u)
        n_y = len(self.settings.y_nodes)
        y, setpoint, aux = numbers[:n_y], numbers[n_y : 2 * n_y], numbers[2 * n_y :]
        if self.settings.signals is None:
            return Reading(y=float(y[0]), setpoint=float(setpoint[0]), u=u)
        return Reading(
            y=np.array(y, float),
            setpoint=np.array(setpoint, float),
            u=u,
            y_aux=np.array(aux, float),
        )

    async def write(self, u) -> bool:
        """Write the input(s) ``u`` (a number, or one per input node); True if it landed."""
        from asyncua import ua

        values = np.atleast_1d(np.asarray(u, dtype=float)).tolist()
        variants = [ua.Variant(v, t) for v, t in zip(values, self._u_types, strict=True)]
        try:
            await asyncio.wait_for(
                self.client.write_values(self.nodes[self._inputs], variants),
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
            "address right? (procrl-plant-server serves a simulated plant)",
            code=1,
        )
    return ServeError(f"cannot open a session on {endpoint}: {name}: {text}", code=1)
