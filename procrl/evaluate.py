"""``python -m procrl.evaluate``: judge a trained run on a protocol.

The command's work is :mod:`procrl.reports.evaluate`.
"""

from procrl.reports.evaluate import cli

__all__ = ["cli"]

if __name__ == "__main__":
    cli()
