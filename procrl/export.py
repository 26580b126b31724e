"""``python -m procrl.export``: a trained controller to ONNX.

The command's work is :mod:`procrl.deploy.export`.
"""

import sys

from procrl.deploy.export import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
