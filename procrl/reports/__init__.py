"""Judging trained runs: a controller against the tuned PI and the optimum on one
protocol (:mod:`.comparison`), the robustness grid (:mod:`.robustness`), and the
commands that write tables and figures (:mod:`.evaluate`, :mod:`.report`,
:mod:`.robustness_report`).
"""
