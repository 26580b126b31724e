"""What ``procrl-serve`` and ``procrl-plant-server`` share about OPC UA: node ids, the
security settings (policy, certificates, user credentials) and certificate files.

Built on ``asyncua`` (its security policies, certificate helpers, trust store and
validator); procrl adds only the checks that turn a wrong setting into one clear line
before anything connects: a missing file, a certificate and key that do not belong
together, a password on the command line. Imports no torch.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import os
import signal
import socket
import stat
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.hazmat.primitives import serialization

USER_ENV = "PROCRL_OPCUA_USER"  # user name for the session (serve) or the one user (server)
PASSWORD_ENV = "PROCRL_OPCUA_PASSWORD"
POLICIES = ("none", "Basic256Sha256")
MODES = ("Sign", "SignAndEncrypt")
ANY_SERVER = "any"  # security.server_certificate=any: accept what the endpoint presents
NAMESPACE = "urn:procrl:plant"  # the simulated plant's namespace (index 2 on its server)
NONE_WARNING = (
    "security=none: the connection is neither signed nor encrypted, and anyone on the "
    "network can read and write the process values; use it only on a test bench"
)


class OpcUaSettingsError(ValueError):
    """An OPC UA setting that cannot work (a node id, a security file, credentials)."""


def check_endpoint(endpoint: str) -> tuple[str, int]:
    """``opc.tcp://HOST:PORT/PATH`` parsed into its host and port (4840 if none)."""
    from urllib.parse import urlparse

    hint = "write endpoint=opc.tcp://HOST:PORT/PATH"
    address = urlparse(endpoint)
    try:
        port = address.port or 4840
    except ValueError:
        raise OpcUaSettingsError(f"endpoint={endpoint!r} has no valid port: {hint}") from None
    if address.scheme != "opc.tcp" or not address.hostname:
        raise OpcUaSettingsError(f"endpoint={endpoint!r} is not an OPC UA address: {hint}")
    return address.hostname, port


def stop_on_signals(stop: asyncio.Event) -> None:
    """SIGINT and SIGTERM set ``stop`` (the loops end cleanly after the current sample)."""
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
            loop.add_signal_handler(sig, stop.set)  # raises outside the main thread


def node_ids(name: str, value: str | Sequence[str]) -> list[str]:
    """``nodes.<name>``: one node id or a list of them, each checked for syntax."""
    from asyncua import ua

    values = [value] if isinstance(value, str) else list(value)
    if not values:
        raise OpcUaSettingsError(f"nodes.{name} is empty: give a node id, e.g. 'ns=2;s={name}'")
    for text in values:
        if not isinstance(text, str):
            raise OpcUaSettingsError(
                f"nodes.{name}={text!r} is not a node id: write it as a string, "
                f"e.g. nodes.{name}='ns=2;s={name}'"
            )
        try:
            ua.NodeId.from_string(text)
        except Exception:  # asyncua raises ValueError or UaStringParsingError
            raise OpcUaSettingsError(
                f"nodes.{name}={text!r} is not an OPC UA node id: write e.g. 'ns=2;s={name}' "
                "(namespace index and string id) or 'ns=2;i=1001' (numeric id)"
            ) from None
    return values


@dataclass(frozen=True)
class Security:
    """The security of one end of a connection (the ``security`` config group).

    Parameters
    ----------
    policy : {"none", "Basic256Sha256"}
    mode : {"Sign", "SignAndEncrypt"}
        Message security with ``Basic256Sha256``.
    certificate, private_key : path or None
        This application's certificate (DER or PEM) and its private key (PEM); required
        unless ``policy`` is ``none``. ``procrl-certificate`` writes a pair.
    server_certificate : path, "any" or None
        For ``procrl-serve`` (required there with a secure policy): the server
        certificate to accept (the connection is refused if the server presents
        another); ``any`` accepts the one the server's endpoint presents, and prints its
        SHA-256 fingerprint.
    trusted : path or None
        For ``procrl-plant-server``: a folder of client certificates (or one file) it
        accepts; None accepts any well-formed, unexpired client certificate.
    credentials_file : path or None
        A file with the user name on its first line and the password on its second;
        None reads ``PROCRL_OPCUA_USER`` and ``PROCRL_OPCUA_PASSWORD``. Never a
        command-line value: those are visible in the process list and shell history.
    """

    policy: str = "Basic256Sha256"
    mode: str = "SignAndEncrypt"
    certificate: str | None = None
    private_key: str | None = None
    server_certificate: str | None = None
    trusted: str | None = None
    credentials_file: str | None = None

    @classmethod
    def from_config(cls, node: Mapping[str, Any]) -> Security:
        known = [f.name for f in fields(cls)]
        unknown = sorted(set(node) - set(known))
        if unknown:
            raise OpcUaSettingsError(
                f"security.{unknown[0]} is not a security setting: they are {', '.join(known)}"
            )
        settings = cls(**{k: (None if v is None else str(v)) for k, v in dict(node).items()})
        settings.check()
        return settings

    @property
    def secure(self) -> bool:
        return self.policy != "none"

    def check(self) -> None:
        """Every file readable, the certificate and key a pair: before connecting."""
        if self.policy not in POLICIES:
            raise OpcUaSettingsError(
                f"security.policy={self.policy!r} is not one of {', '.join(POLICIES)}"
            )
        if self.mode not in MODES:
            raise OpcUaSettingsError(
                f"security.mode={self.mode!r} is not one of {', '.join(MODES)}"
            )
        if not self.secure:
            return
        if self.certificate is None or self.private_key is None:
            raise OpcUaSettingsError(
                f"security={self.policy} {self.mode} needs security.certificate=<file> and "
                "security.private_key=<file> (procrl-certificate out=<stem> writes "
                "a pair), or security=none on a test bench"
            )
        certificate = load_certificate(self.certificate, "security.certificate")
        key = _load_key(self.private_key)
        if _public_der(certificate.public_key()) != _public_der(key.public_key()):
            raise OpcUaSettingsError(
                f"security.private_key={self.private_key} is not the key of "
                f"security.certificate={self.certificate}: give the key the certificate "
                "was made with"
            )
        if self.server_certificate not in (None, ANY_SERVER):
            load_certificate(self.server_certificate, "security.server_certificate")
        if self.trusted is not None and not Path(self.trusted).exists():
            raise OpcUaSettingsError(
                f"security.trusted={self.trusted}: no such folder or file of client certificates"
            )

    def application_uri(self) -> str | None:
        """The URI in this application's certificate (OPC UA peers check it)."""
        if self.certificate is None:
            return None
        return certificate_uri(load_certificate(self.certificate, "security.certificate"))


def credentials(settings: Security) -> tuple[str, str] | None:
    """``(user, password)`` from the credentials file or the environment; None if
    neither gives a user."""
    if settings.credentials_file is not None:
        path = Path(settings.credentials_file)
        try:
            lines = path.read_text().splitlines()
        except OSError as error:
            raise OpcUaSettingsError(
                f"security.credentials_file={path}: cannot be read ({error.strerror})"
            ) from None
        if len(lines) < 2 or not lines[0].strip():
            raise OpcUaSettingsError(
                f"security.credentials_file={path} must hold the user name on its first "
                "line and the password on its second"
            )
        if os.name == "posix" and path.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
            import warnings

            warnings.warn(
                f"security.credentials_file={path} is readable by other users: chmod 600 {path}",
                stacklevel=2,
            )
        return lines[0].strip(), lines[1]
    user, password = os.environ.get(USER_ENV), os.environ.get(PASSWORD_ENV)
    if not user:
        if password:
            raise OpcUaSettingsError(f"{PASSWORD_ENV} is set but {USER_ENV} is not: set both")
        return None
    return user, password or ""


def same_secret(given: str | None, expected: str) -> bool:
    """Constant-time comparison of a password."""
    return given is not None and hmac.compare_digest(given.encode(), expected.encode())


def refuse_secrets_on_command_line(args: Sequence[str]) -> str | None:
    """The message for an override that tries to pass a user or a password."""
    for arg in args:
        key = arg.split("=", 1)[0].lstrip("+~").lower()
        if "password" in key or key.endswith((".user", ".username")):
            return (
                f"{key}: user names and passwords are never read from the command line "
                f"(it shows in the process list and the shell history): set {USER_ENV} and "
                f"{PASSWORD_ENV}, or security.credentials_file=<file> (user on line 1, "
                "password on line 2)"
            )
    return None


def check_command_line(
    prog: str,
    config_name: str,
    args: Sequence[str],
    *checks: Callable[[Sequence[str]], str | None],
    overrides: Callable[[str, str, Sequence[str]], None] | None = None,
) -> None:
    """Exit 2 with one line for a user or password among the overrides, for what any of
    ``checks`` objects to, or for a mistyped key (``overrides``: the command's check of
    them, by default :func:`procrl_runtime.overrides.check_overrides` on the runtime's
    configs)."""
    from procrl_runtime.overrides import check_overrides

    for check in (refuse_secrets_on_command_line, *checks):
        message = check(args)
        if message is not None:
            print(f"{prog}: {message}", file=sys.stderr)
            sys.exit(2)
    (overrides or check_overrides)(prog, config_name, args)


def load_certificate(path: str, setting: str) -> x509.Certificate:
    data = _read(path, setting)
    for loader in (x509.load_der_x509_certificate, x509.load_pem_x509_certificate):
        try:
            return loader(data)
        except ValueError:
            continue
    raise OpcUaSettingsError(f"{setting}={path} is not a certificate (DER or PEM)")


def certificate_der(path: str, setting: str) -> bytes:
    return load_certificate(path, setting).public_bytes(serialization.Encoding.DER)


def fingerprint(der: bytes) -> str:
    """SHA-256 of a DER certificate, as ``AB:CD:…`` (what certificate tools show)."""
    digest = hashlib.sha256(der).hexdigest().upper()
    return ":".join(digest[i : i + 2] for i in range(0, len(digest), 2))


def certificate_uri(certificate: x509.Certificate) -> str | None:
    try:
        names = certificate.extensions.get_extension_for_class(x509.SubjectAlternativeName)
    except x509.ExtensionNotFound:
        return None
    uris = names.value.get_values_for_type(x509.UniformResourceIdentifier)
    return uris[0] if uris else None


def make_certificate(
    stem: str | Path, *, role: str, name: str, days: int = 365
) -> tuple[Path, Path]:
    """Write a self-signed OPC UA application certificate ``<stem>.der`` and its key
    ``<stem>.pem`` (mode 600), with the URI ``urn:<host>:procrl:<name>``, for a
    ``client`` (procrl-serve) or a ``server`` (procrl-plant-server)."""
    from asyncua.crypto.cert_gen import (
        dump_private_key_as_pem,
        generate_private_key,
        generate_self_signed_app_certificate,
    )
    from cryptography.x509.oid import ExtendedKeyUsageOID

    if role not in ("client", "server"):
        raise OpcUaSettingsError(f"role={role!r} must be client or server")
    host = socket.gethostname()
    uri = f"urn:{host}:procrl:{name}"
    usage = ExtendedKeyUsageOID.CLIENT_AUTH if role == "client" else ExtendedKeyUsageOID.SERVER_AUTH
    key = generate_private_key()
    names = [x509.UniformResourceIdentifier(uri), x509.DNSName(host), x509.DNSName("localhost")]
    certificate = generate_self_signed_app_certificate(
        key, name, {"organizationName": "procrl"}, names, extended=[usage], days=days
    )
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    cert_path, key_path = stem.with_suffix(".der"), stem.with_suffix(".pem")
    cert_path.write_bytes(certificate.public_bytes(serialization.Encoding.DER))
    key_path.touch(mode=0o600)
    key_path.chmod(0o600)
    key_path.write_bytes(dump_private_key_as_pem(key))
    return cert_path, key_path


def _read(path: str, setting: str) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as error:
        raise OpcUaSettingsError(
            f"{setting}={path}: cannot be read ({error.strerror or error})"
        ) from None


def _load_key(path: str):
    data = _read(path, "security.private_key")
    for loader in (serialization.load_pem_private_key, serialization.load_der_private_key):
        try:
            return loader(data, password=None)
        except (ValueError, TypeError):
            continue
    raise OpcUaSettingsError(
        f"security.private_key={path} is not an unencrypted private key (PEM or DER)"
    )


def _public_der(key: Any) -> bytes:
    return key.public_bytes(
        serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
    )
