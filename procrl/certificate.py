"""``python -m procrl.certificate``: make an OPC UA certificate.

The command's work is :mod:`procrl.deploy.certificate`.
"""

from procrl.deploy.certificate import cli

__all__ = ["cli"]

if __name__ == "__main__":
    cli()
