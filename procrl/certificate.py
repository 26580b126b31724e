"""``python -m procrl.certificate``: make an OPC UA certificate.

The command's work is :mod:`procrl.deploy.certificate`.
"""

import sys

from procrl.deploy.certificate import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
