"""``python -m procrl.report``: the table of a sweep's runs.

The command's work is :mod:`procrl.reports.report`.
"""

from procrl.reports.report import main

__all__ = ["main"]

if __name__ == "__main__":
    main()
