"""``python -m procrl.serve``: run a controller on a plant over OPC UA.

The command's work is :mod:`procrl.deploy.serve`.
"""

from procrl.deploy.serve import cli

__all__ = ["cli"]

if __name__ == "__main__":
    cli()
