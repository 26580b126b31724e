"""``python -m procrl.export``: a trained controller to ONNX.

The command's work is :mod:`procrl.deploy.export`.
"""

from procrl.deploy.export import cli

__all__ = ["cli"]

if __name__ == "__main__":
    cli()
