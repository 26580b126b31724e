"""``python -m procrl.plant_server``: a simulated plant served over OPC UA.

The command's work is :mod:`procrl.deploy.plant_server`.
"""

from procrl.deploy.plant_server import cli

__all__ = ["cli"]

if __name__ == "__main__":
    cli()
