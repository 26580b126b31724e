"""What every ``procrl.evaluate`` shares, whoever the judged controller is (a run's, or
one from outside procrl): its progress lines, the evaluation of a plant of several
loops or an ODE plant, and the files of a drift grid."""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from procrl.baselines.decentralised import pi_record
from procrl.plant.build import make_protocols
from procrl.plant.protocol import TEST_SETPOINTS, Protocol
from procrl.plant.setpoints import SetpointSchedule
from procrl.reports.comparison import compare, write_report
from procrl.reports.robustness import RobustnessGrid, run_vector_grid, vector_cells
from procrl.reports.robustness import markdown as robustness_markdown
from procrl.reports.robustness import write as write_robustness


class JudgeError(ValueError):
    """A protocol that cannot be run on the plant given (a drift it does not have)."""


def say(message: str) -> None:
    """A progress line on stderr: the PI's tuning and the optimum take seconds to
    minutes, and a bar (the optimum's steps, the grid's cells) shows only on a terminal."""
    print(f"procrl.evaluate: {message}", file=sys.stderr, flush=True)


def say_what_runs(
    protocol: Protocol | RobustnessGrid,
    pi: bool,
    horizon: int | None,
    simc: bool,
    judged: str = "the controller",
) -> None:
    names = [judged, *(["the PI"] if pi else []), *(["the SIMC PI"] if simc else [])]
    names += [f"the optimum (horizon {horizon})"] if horizon else []
    who = ", ".join(names)
    if isinstance(protocol, RobustnessGrid):
        say(f"scoring {who} on each cell of the drift grid and each step")
    else:
        say(f"scoring {who} on {len(protocol.setpoints)} episodes of {protocol.steps} steps")


def grid_files(result: dict, output_dir: Path) -> dict:
    """A drift grid's result written (``robustness.json``, ``.md``, ``.png``), with its
    table and the files."""
    paths = write_robustness(result, output_dir)
    return {**result, "table": robustness_markdown(result), "files": [str(p) for p in paths]}


def siso_record(plant: Any, pi: Any, simc: Any, point: Any) -> dict:
    """What a report on a plant of one loop keeps of it and of its PIs: the transfer
    function, the PIs' gains and the operating point (its units), where there are ones."""
    record: dict = {"plant": {"num": list(plant.num), "den": list(plant.den), "delay": plant.delay}}
    for key, controller in (("pi_gains", pi), ("simc_gains", simc)):
        if controller is not None:
            record[key] = {"kp": controller.kp, "ki": controller.ki}
    if point is not None:
        record["operating_point"] = point.as_dict()
    return record


def judge_vector(
    judged: Any,
    plant: Any,
    protocol: Protocol | RobustnessGrid,
    setpoints: SetpointSchedule,
    output_dir: Path,
    *,
    pi_for: Callable[[Protocol], Any],
    horizon: int | None,
    record: dict,
    label: str = "the controller",
) -> dict:
    """A plant of several loops or an ODE plant: the test set-points of ``setpoints``
    (placed in their range) unless ``protocol.setpoints`` gives others, the PI per loop
    ``pi_for(validation protocol)`` gives (None: none), the receding-horizon optimum.
    ``record``: what the report adds about the judged controller (its run, its spec)."""
    validation, test = make_protocols(plant, setpoints)
    grid = isinstance(protocol, RobustnessGrid)
    if grid:
        try:
            vector_cells(plant, protocol)  # the drifts it names, before any minute is spent
        except ValueError as error:
            raise JudgeError(str(error)) from None
    elif list(protocol.setpoints) == list(TEST_SETPOINTS):  # not given: the plant's own test
        protocol = replace(protocol, setpoints=test.setpoints, figure_episodes=test.figure_episodes)
    pi = pi_for(validation)
    output_dir.mkdir(parents=True, exist_ok=True)
    say_what_runs(protocol, pi is not None, horizon, False, label)
    if grid:
        result = run_vector_grid(judged, plant, protocol, test, pi=pi, optimum_horizon=horizon)
        return grid_files({**result, **record}, output_dir)
    report, rollouts = compare(
        judged, plant, protocol, pi=pi, optimum_horizon=horizon, progress=True
    )
    report.update(record)
    if pi is not None:
        report["pi_gains"] = pi_record(pi)
    paths = write_report(report, rollouts, output_dir, dt=plant.period, plant=plant)
    report["files"] = [str(p) for p in paths]
    return report
