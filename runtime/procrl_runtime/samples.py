"""``samples.csv`` of ``procrl-serve``: a row per sample, and the line a minute."""

from __future__ import annotations

import csv
import logging
import shlex
from collections import Counter
from datetime import datetime
from pathlib import Path

import numpy as np

from procrl_runtime.client import PROG
from procrl_runtime.metadata import META_RUN
from procrl_runtime.supervisor import (
    MODEL_DRIFT,
    NOT_FAULTS,
    Decision,
    Reading,
)

SAMPLES_FILE = "samples.csv"  # one row per sample, in the serve run folder
COLUMNS = (
    "time_utc",  # when the sample was read (ISO 8601, UTC)
    "elapsed_s",  # seconds since the loop started
    "sample",  # 0, 1, …
    "y",  # the output read (empty when none)
    "setpoint_read",  # the set-point read
    "setpoint",  # the set-point used (clipped to the trained range)
    "u_before",  # the input the plant had before this sample
    "u",  # the input chosen: the controller's, the PI's or the one held (empty: none yet)
    "written",  # 1 if u was written to the plant in this sample, else 0
    "source",  # rl, pi or hold
    "status",  # ok, or the sample's events joined by ';'
    "drift",  # z² of the model's gain error (procrl.runtime.DriftMonitor's statistic)
)
# the columns that hold one value per output or input: for a controller of several
# loops each becomes one column per signal, "<column>.<name>" (e.g. y.xD, u.R), and the
# measured outputs without a set-point follow y as y_aux.<name>
PER_OUTPUT = ("y", "setpoint_read", "setpoint", "drift")
PER_INPUT = ("u_before", "u")


def columns(signals: dict[str, list[str]] | None = None, *, drift: bool = True) -> list[str]:
    """The header of ``samples.csv``: :data:`COLUMNS`, or for several loops (``signals``:
    the names of ``OnnxController.signals``) one column per output and input; without
    ``drift`` (a controller without an internal model to monitor) no ``drift`` column."""
    kept = [c for c in COLUMNS if drift or c != "drift"]
    if signals is None:
        return kept
    header: list[str] = []
    for column in kept:
        if column in PER_OUTPUT:
            header += [f"{column}.{name}" for name in signals["y"]]
            if column == "y":
                header += [f"y_aux.{name}" for name in signals["y_aux"]]
        elif column in PER_INPUT:
            header += [f"{column}.{name}" for name in signals["u"]]
        else:
            header.append(column)
    return header


log = logging.getLogger(PROG)


def _cell(value: float | None) -> str:
    """The exact double: what was read from, or written to, the plant's Double nodes (a
    float32 actor output widened to a double shows 16-17 digits, and a replay of the log
    needs every one of them)."""
    return "" if value is None else repr(float(value))


def _cells(value, count: int | None) -> list[str]:
    """One cell (``count`` None: one loop), or ``count`` cells (empty when no value)."""
    if count is None:
        return [_cell(value)]
    if value is None:
        return [""] * count
    return [_cell(v) for v in value]


def _short(value) -> str:
    """A value of the line a minute: 4 digits, a list of them for several."""
    if np.ndim(value) == 0:
        return f"{float(value):.4g}"
    return "[" + " ".join(f"{float(v):.4g}" for v in value) + "]"


def identify_command(samples: Path, metadata: dict) -> str:
    """The ``procrl.identify`` line that re-identifies the plant from the loop's log
    ``samples``, for the fine-tune of the controller whose ONNX ``metadata`` names its
    training run."""
    words = ["python", "-m", "procrl.identify", f"data={samples.resolve()}"]
    run = metadata.get(META_RUN)
    if run:
        return shlex.join([*words, f"init={run}"])
    return f"{shlex.join(words)} init=<the controller's training run>"


class SampleLog:
    """``samples.csv`` (a row per sample, line-buffered: on disk as it is written) and
    the line a minute."""

    def __init__(
        self,
        path: Path,
        report_every: float,
        signals: dict[str, list[str]] | None = None,
        *,
        drift: bool = True,
        console: bool = True,
        identify: str = "",
    ) -> None:
        self.path = path
        self._console = console  # the line a minute (a simulated loop has none)
        self._identify = identify  # the command a drift warning names (identify_command)
        self._file = path.open("w", newline="", buffering=1)
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._writer.writerow(columns(signals, drift=drift))
        self._drift = drift  # the controller's drift monitor's column
        # cells per output, extra measurement and input (None: one loop, one cell each)
        self._sizes = (
            (None, None, None)
            if signals is None
            else (len(signals["y"]), len(signals["y_aux"]), len(signals["u"]))
        )
        self.report_every = report_every
        self._window: Counter[str] = Counter()
        self.totals: Counter[str] = Counter()
        self._next_report = 0.0  # a line at the first sample: the loop runs
        self._events: set[str] = set()

    def write(
        self,
        sample: int,
        read_at: datetime,
        elapsed: float,
        reading: Reading,
        decision: Decision,
        written: bool,
    ) -> None:
        n_y, n_aux, n_u = self._sizes
        aux = [] if n_aux is None else _cells(reading.y_aux, n_aux)
        self._writer.writerow(
            [
                read_at.isoformat(timespec="milliseconds"),
                f"{elapsed:.3f}",
                sample,
                *_cells(reading.y, n_y),
                *aux,
                *_cells(reading.setpoint, n_y),
                *_cells(decision.setpoint, n_y),
                *_cells(decision.u_before, n_u),
                *_cells(decision.u, n_u),
                int(written),
                decision.source,
                decision.status,
                *(_cells(decision.drift, n_y) if self._drift else []),
            ]
        )
        for counter in (self._window, self.totals):
            counter[decision.source] += 1
            counter["faults"] += any(e not in NOT_FAULTS for e in decision.events)
        self._note_events(sample, decision)
        if self._console and elapsed >= self._next_report:
            self._next_report += self.report_every
            print(self._report_line(sample, reading, decision), flush=True)
            self._window.clear()

    def _note_events(self, sample: int, decision: Decision) -> None:
        """Log each kind of fault when it starts and when it clears (not every sample);
        the drift monitor's flag when it rises and when the model matches again, which
        a sample the controller did not act on says nothing of."""
        now = {e for e in decision.events if e not in NOT_FAULTS or e == MODEL_DRIFT}
        if decision.source != "rl" and MODEL_DRIFT in self._events:
            now.add(MODEL_DRIFT)  # not judged in this sample: as it was
        for event in sorted(now - self._events):
            if event == MODEL_DRIFT:
                log.warning(
                    "sample %d: %s: the internal model no longer matches the plant (the "
                    "last two set-point responses agree, docs/deploy.md); the controller "
                    "acts as before. Re-identify from this log: %s",
                    sample,
                    event,
                    self._identify or f"python -m procrl.identify data={self.path.resolve()}",
                )
                continue
            log.warning("sample %d: %s (%s, u=%s)", sample, event, decision.source, decision.u)
        for event in sorted(self._events - now):
            if event == MODEL_DRIFT:
                log.warning(
                    "sample %d: %s cleared: the model matches the plant again", sample, event
                )
                continue
            log.warning("sample %d: %s cleared", sample, event)
        self._events = now

    def _report_line(self, sample: int, reading: Reading, decision: Decision) -> str:
        w = self._window
        values = (
            f"y {_short(reading.y)} sp {_short(decision.setpoint)}"
            if reading.y is not None and decision.setpoint is not None
            else "no reading"
        )
        u = "—" if decision.u is None else _short(decision.u)
        return (
            f"{datetime.now().strftime('%H:%M:%S')} sample {sample}: {values} u {u} "
            f"({decision.source}) | since last line: rl {w['rl']}, pi {w['pi']}, "
            f"hold {w['hold']}, faulty samples {w['faults']}"
        )

    def close(self) -> None:
        self._file.close()
