"""``python -m procrl.serve``: run a controller on a plant over OPC UA.

The command is the runtime's (``procrl-serve``, :mod:`procrl_runtime.serve`).
"""

from procrl_runtime.serve import cli

__all__ = ["cli"]

if __name__ == "__main__":
    cli()
