"""What a robustness grid is doing, on stderr: its plan, an estimate after the first
run, then a bar with an ETA on a terminal or a line every tenth of the runs in a log
(:func:`procrl.reports.robustness.run_grid` runs minutes with the optimum on)."""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

from tqdm import tqdm

from procrl.baselines.reference import PI, RL
from procrl.baselines.simc import SIMC
from procrl.plant.protocol import Protocol


@dataclass(frozen=True)
class GridRun:
    """One cell or step of a grid: a plant on a protocol, and where it lies in the grid."""

    name: str
    plant: object
    protocol: Protocol
    where: dict = field(default_factory=dict)

    @property
    def weight(self) -> int:
        """What its time grows with (the optimum's programs): episodes × samples."""
        return len(self.protocol.setpoints) * self.protocol.steps


class GridProgress:
    """What a grid is doing, on stderr: its runs take minutes with the optimum on (a
    receding-horizon program per step). A plan first (the runs, their episodes, the
    controllers), the first run's time as an estimate of the rest, then a bar with an ETA
    on a terminal, or else a line every tenth of the runs, so that a log shows it moving
    without a line per run. ``progress``: None, the bar only when stderr is a terminal;
    True, the bar always; False, silent."""

    def __init__(self, name: str, plan: str, runs: list[GridRun], progress: bool | None):
        self.name, self.runs, self.total = name, runs, len(runs)
        self.weight = sum(run.weight for run in runs)
        self.shown = progress is not False
        self._say(plan)
        self.bar = tqdm(
            total=self.total,
            unit="cell",
            desc=name,
            disable=None if progress is None else not progress,
        )
        self.lines = self.shown and self.bar.disable  # no bar: a log
        self.every = max(1, math.ceil(self.total / 10))
        self.done = self.done_weight = 0
        self.started = time.monotonic()

    def __enter__(self) -> GridProgress:
        return self

    def __exit__(self, *_) -> None:
        self.bar.close()

    def each(self):
        """Every run, counted once the loop's body has run it."""
        for run in self.runs:
            self.bar.set_postfix_str(run.name)  # the cell running, for the minute it runs
            yield run
            self._count(run)

    def _count(self, run: GridRun) -> None:
        self.done += 1
        self.done_weight += run.weight
        self.bar.update()
        elapsed = time.monotonic() - self.started
        rest = elapsed / max(self.done_weight, 1) * (self.weight - self.done_weight)
        where = f"cell {self.done}/{self.total} ({run.name})"
        if self.done == self.total:
            if self.lines:  # a bar shows its own total
                self._say(f"{self.total} cells in {duration(elapsed)}")
        elif self.done == 1:
            self._say(f"{where} in {duration(elapsed)}: about {duration(rest)} for the rest")
        elif self.lines and self.done % self.every == 0:
            self._say(f"{where}, {duration(elapsed)} in, ETA {duration(rest)}")

    def _say(self, text: str) -> None:
        if self.shown:  # beside the bar, not through it
            tqdm.write(f"{self.name}: {text}", file=sys.stderr)


def duration(seconds: float) -> str:
    """``42 s``, ``7 min 05 s``, ``1 h 02 min``: a time as a log's reader takes it in."""
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


def grid_plan(
    cells: int, cell_test: Protocol, steps: list[Protocol], skipped: int, controllers: list[str]
) -> str:
    """The start line: how many cells, of how many episodes, for which controllers."""
    cannot = f"; {skipped} more cannot be simulated" if skipped else ""
    text = f"{cells} cells of the drift grid ({_episodes(cell_test)} each{cannot})"
    if steps:
        text += f" and {len(steps)} steps ({_episodes(steps[0])} each)"
    return (
        f"{text}, {cell_test.steps} samples an episode, for {', '.join(controllers)}; "
        "an estimate of the time after the first cell"
    )


def _episodes(protocol: Protocol) -> str:
    count = len(protocol.setpoints)
    return f"{count} episode{'s' if count != 1 else ''}"


def controllers(pi, simc, optimum_horizon: int | None) -> list[str]:
    names = [RL, *([PI] if pi is not None else []), *([SIMC] if simc is not None else [])]
    return names + ([f"the optimum (horizon {optimum_horizon})"] if optimum_horizon else [])
