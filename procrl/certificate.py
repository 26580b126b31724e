"""``python -m procrl.certificate``: write a self-signed OPC UA certificate and key.

The command is the runtime's (``procrl-certificate``, :mod:`procrl_runtime.certificate`).
"""

from procrl_runtime.certificate import cli

__all__ = ["cli"]

if __name__ == "__main__":
    cli()
