"""Write a self-signed OPC UA certificate and key: ``procrl-certificate``.

``procrl-certificate out=<stem> [role=client|server] [name=<name>] [days=365]``
writes ``<stem>.der`` (the certificate) and ``<stem>.pem`` (its private key, mode 600)
for ``procrl-serve`` (``role=client``, the default) or ``procrl-plant-server``
(``role=server``), with asyncua's certificate generator. Give the other side the
``.der`` file: the server trusts clients in ``security.trusted``, the client pins the
server with ``security.server_certificate``.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig, OmegaConf

from procrl_runtime.files import CONF_DIR
from procrl_runtime.opcua import OpcUaSettingsError, fingerprint, make_certificate
from procrl_runtime.overrides import check_overrides

PLANT = "plant_server"  # the server's default name

PROG = "procrl-certificate"


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="certificate")
def main(cfg: DictConfig) -> None:
    """Hydra entry point: writes the pair, or exits 2 with one line naming the problem."""
    if OmegaConf.is_missing(cfg, "out") or not str(cfg.out):
        _fail(f"out=<stem> is required: python -m {PROG} out=<stem> [role=client|server]")
    days = cfg.days
    if isinstance(days, bool) or not isinstance(days, int) or days < 1:
        _fail(f"days={days!r} must be a whole number >= 1")
    role = str(cfg.role)
    name = str(cfg.name) if cfg.name is not None else ("serve" if role == "client" else PLANT)
    try:
        cert, key = make_certificate(str(cfg.out), role=role, name=name, days=days)
    except OpcUaSettingsError as error:
        _fail(str(error))
    except OSError as error:
        _fail(f"out={cfg.out}: cannot write ({error.strerror})")
    print(f"written: {cert} (SHA-256 {fingerprint(cert.read_bytes())}) and {key}")


def _fail(message: str) -> None:
    print(f"{PROG}: {message}", file=sys.stderr)
    sys.exit(2)


def cli() -> None:
    """``procrl-certificate``: procrl's own message for a mistyped key, then
    hydra."""
    check_overrides(PROG, "certificate", sys.argv[1:])
    main()


if __name__ == "__main__":
    cli()
