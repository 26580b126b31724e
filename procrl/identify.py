"""``python -m procrl.identify data=<csv> u_min=… u_max=…``: a plant model from its data.

The command's work is :mod:`procrl.identification.command`.
"""

import os

# One BLAS thread, set before numpy loads (a user's own setting wins): the fit's dot
# products over a long record (10^5 samples) take milliseconds each with OpenBLAS's
# threads on a busy two-core machine and microseconds without (benchmarks/identification.py)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from procrl.identification.command import cli  # after the thread setting

__all__ = ["cli"]

if __name__ == "__main__":
    cli()
