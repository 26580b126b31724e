"""``python -m procrl.identify data=<csv> u_min=… u_max=…``: a plant model from its data.

The command's work is :mod:`procrl.identification.command`.
"""

from procrl.identification.command import cli

__all__ = ["cli"]

if __name__ == "__main__":
    cli()
