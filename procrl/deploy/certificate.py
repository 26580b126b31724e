"""Write a self-signed OPC UA certificate and key: ``python -m procrl.certificate``.

``python -m procrl.certificate out=<stem> [role=client|server] [name=<name>] [days=365]``
writes ``<stem>.der`` (the certificate) and ``<stem>.pem`` (its private key, mode 600)
for ``procrl.serve`` (``role=client``, the default) or ``procrl.plant_server``
(``role=server``), with asyncua's certificate generator. Give the other side the
``.der`` file: the server trusts clients in ``security.trusted``, the client pins the
server with ``security.server_certificate``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from procrl.deploy.opcua import OpcUaSettingsError, fingerprint, make_certificate

PROG = "procrl.certificate"
KEYS = ("out", "role", "name", "days")
USAGE = f"usage: python -m {PROG} out=<stem> [role=client|server] [name=<name>] [days=365]"


def main(args: Sequence[str] | None = None) -> int:
    """0 on success, 2 (one line on stderr) on bad input."""
    args = list(sys.argv[1:] if args is None else args)
    if any(a in ("-h", "--help", "help") for a in args):
        print(USAGE)
        return 0
    values: dict[str, str] = {}
    for arg in args:
        key, equals, value = arg.partition("=")
        if not equals or key not in KEYS or not value:
            print(
                f"{PROG}: {arg!r} is not one of {', '.join(k + '=…' for k in KEYS)} ({USAGE})",
                file=sys.stderr,
            )
            return 2
        values[key] = value
    if "out" not in values:
        print(f"{PROG}: out=<stem> is required ({USAGE})", file=sys.stderr)
        return 2
    role = values.get("role", "client")
    try:
        days = int(values.get("days", "365"))
        if days < 1:
            raise ValueError
    except ValueError:
        print(f"{PROG}: days={values['days']!r} must be a whole number >= 1", file=sys.stderr)
        return 2
    name = values.get("name", "serve" if role == "client" else "plant_server")
    try:
        cert, key = make_certificate(values["out"], role=role, name=name, days=days)
    except OpcUaSettingsError as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"{PROG}: out={values['out']}: cannot write ({error.strerror})", file=sys.stderr)
        return 2
    print(f"written: {cert} (SHA-256 {fingerprint(cert.read_bytes())}) and {key}")
    return 0
