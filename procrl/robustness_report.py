"""``python -m procrl.robustness_report``: the robustness table and figure of several runs.

The command's work is :mod:`procrl.reports.robustness_report`.
"""

from procrl.reports.robustness_report import main

__all__ = ["main"]

if __name__ == "__main__":
    main()
