"""A plant's measured record, read from CSV and checked before any fitting: the input
``u`` and the output ``y`` at a uniform sampling period, in deviations from the
operating point the record starts at."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MIN_SAMPLES = 50  # fewer cannot hold a step and its settling for three or four parameters
UNIFORM_TOLERANCE = 1e-3  # relative spread of the time steps still read as one period


class DataError(ValueError):
    """A record that cannot be identified: the message names the problem and the fix."""


@dataclass(frozen=True)
class Record:
    """A uniformly sampled record of one input and one output.

    ``u[k]`` is applied from sample ``k`` to ``k + 1``; ``y[k]`` is measured at sample
    ``k`` (before ``u[k]`` acts), the convention of :class:`procrl.plant.spec.PlantSpec`.

    Parameters
    ----------
    u, y : array of shape ``[N]``
        Input [u unit] and output [y unit] as recorded.
    dt : float > 0
        Sampling period [time unit].
    source : str
        Where the record came from (a file name), for reports.
    segments : tuple of (start, stop)
        The record's contiguous runs of samples, ``u[start:stop]``, in order: a gap in
        the log (missing rows, empty cells) ends one and starts the next; the fit
        restarts its simulation at each. Empty: one segment, the whole record.
    u_name, y_name : str
        The columns the input and output were read from (the plant's tag names).
    u_unit, y_unit, time_unit : str
        Their units where the header says them (``Temp [°C]``, ``OP (%)``; a time column
        of date-times is in seconds), else "".
    notes : tuple of str
        What the reader changed on the way (duplicates dropped, jitter read at the
        median period), each one line for the user.
    """

    u: np.ndarray
    y: np.ndarray
    dt: float
    source: str = ""
    segments: tuple[tuple[int, int], ...] = ()
    u_name: str = "u"
    y_name: str = "y"
    u_unit: str = ""
    y_unit: str = ""
    time_unit: str = ""
    notes: tuple[str, ...] = ()

    @property
    def runs(self) -> tuple[tuple[int, int], ...]:
        """``segments``, or the whole record as one when it has none."""
        return self.segments or ((0, self.samples),)

    @property
    def samples(self) -> int:
        return int(self.u.size)

    @property
    def u0(self) -> float:
        """The input of the operating point the record starts at [u unit]."""
        return float(self.u[0])

    @property
    def first_move(self) -> int:
        """The first sample at which the input leaves ``u0``."""
        return int(np.argmax(self.u != self.u[0]))

    @property
    def y0(self) -> float:
        """The output at the starting operating point: the mean of the samples the input
        has not yet reached (at least the first) [y unit]."""
        return float(np.mean(self.y[: self.first_move + 1]))

    def summary(self) -> dict:
        """What identification.json records of the data."""
        return {
            "source": self.source,
            "samples": self.samples,
            "dt": self.dt,
            "duration": self.dt * self.samples,
            "initial_u": self.u0,
            "initial_y_mean": self.y0,
            "u": {"min": float(self.u.min()), "max": float(self.u.max())},
            "y": {"min": float(self.y.min()), "max": float(self.y.max())},
            "input_moves": int(np.count_nonzero(np.diff(self.u))),
        }


def read_csv(
    path: str | Path,
    *,
    time: str | None = "time",
    u: str = "u",
    y: str = "y",
    dt: float | None = None,
) -> Record:
    """The columns ``time`` (or the period ``dt``), ``u`` and ``y`` of a CSV with a header.

    The sampling period is the time column's step, which must be uniform and
    increasing; with ``time`` null (or a file without that column) ``dt`` gives it.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"data={path}: no such file; give the CSV of the record (data=<csv>)")
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    if not rows:
        raise DataError(f"data={path} is empty; give a CSV with a header row ({time}, {u}, {y})")
    header = [name.strip() for name in rows[0]]
    has_time = time is not None and time in header
    if time is not None and not has_time and dt is None:
        raise DataError(
            f"data={path} has no column {time!r} (columns: {', '.join(header)}): name the time "
            f"column (time=<name>), or give the sampling period instead (dt=<period>)"
        )
    wanted = {"u": u, "y": y} | ({"time": time} if has_time else {})
    for role, name in wanted.items():
        if name not in header:
            raise DataError(
                f"data={path} has no column {name!r} for {role} (columns: {', '.join(header)}): "
                f"name it with {role}=<column>"
            )
    columns = {role: _column(path, rows, header.index(name), name) for role, name in wanted.items()}
    if has_time:
        period = _period(path, columns["time"], time)
        if dt is not None and not math.isclose(dt, period, rel_tol=UNIFORM_TOLERANCE):
            raise DataError(
                f"dt={dt} disagrees with the time column {time!r} of data={path} (step "
                f"{period:g}): drop dt=, or time=null to use dt"
            )
    else:
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
            raise DataError(f"dt must be a sampling period > 0, got {dt!r}")
        period = float(dt)
    return Record(u=columns["u"], y=columns["y"], dt=period, source=path.name)


def _column(path: Path, rows: list[list[str]], index: int, name: str) -> np.ndarray:
    values = []
    for line, row in enumerate(rows[1:], start=2):
        try:
            values.append(float(row[index]))
        except (IndexError, ValueError):
            cell = row[index] if index < len(row) else ""
            raise DataError(
                f"data={path} line {line}: column {name!r} holds {cell!r}, not a number; "
                "fill or drop that row"
            ) from None
    column = np.asarray(values, dtype=float)
    bad = np.flatnonzero(~np.isfinite(column))
    if bad.size:
        raise DataError(
            f"data={path} line {bad[0] + 2}: column {name!r} is {column[bad[0]]} "
            f"({bad.size} non-finite value(s)); fill or drop those rows"
        )
    return column


def _period(path: Path, time: np.ndarray, name: str) -> float:
    steps = np.diff(time)
    if steps.size == 0:
        return 1.0  # one row: refused for its length by check_record
    if np.any(steps <= 0):
        line = int(np.argmax(steps <= 0)) + 3
        raise DataError(
            f"data={path} line {line}: the time column {name!r} does not increase; sort the "
            "rows by time and drop repeated samples"
        )
    period = float(np.median(steps))
    spread = float(np.max(np.abs(steps - period)))
    if spread > UNIFORM_TOLERANCE * period:
        line = int(np.argmax(np.abs(steps - period))) + 3
        raise DataError(
            f"data={path} line {line}: the time column {name!r} is not uniform (step "
            f"{period:g}, one of {period + spread:g} or {period - spread:g}); resample the "
            "record at one period"
        )
    return period


def check_record(record: Record, u_min: float, u_max: float) -> None:
    """Refuse a record that cannot identify a model: too short, an input that never
    moves, or an input outside the actuator limits ``[u_min, u_max]``."""
    for name, value in (("u_min", u_min), ("u_max", u_max)):
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise DataError(f"{name} must be the actuator's limit (a number), got {value!r}")
    if not u_min < u_max:
        raise DataError(f"u_min = {u_min} must be below u_max = {u_max}")
    if record.samples < MIN_SAMPLES:
        raise DataError(
            f"data={record.source} has {record.samples} samples; identification needs at least "
            f"{MIN_SAMPLES}: record longer, through the steps and their settling"
        )
    span = float(np.ptp(record.u))
    if span <= 1e-9 * max(abs(u_max - u_min), 1.0):
        raise DataError(
            f"data={record.source}: the input {record.u0:g} never moves (no excitation): "
            "record a step test or operating data where the input changes"
        )
    if record.first_move >= record.samples - MIN_SAMPLES // 5:
        raise DataError(
            f"data={record.source}: the input first moves at sample {record.first_move} of "
            f"{record.samples}, too late to see the response; record longer after the step"
        )
    outside = np.flatnonzero((record.u < u_min) | (record.u > u_max))
    if outside.size:
        k = outside[0]
        raise DataError(
            f"data={record.source} sample {k}: u = {record.u[k]:g} lies outside the limits "
            f"[{u_min:g}, {u_max:g}] ({outside.size} sample(s)); give the actuator's real "
            "limits (u_min=, u_max=)"
        )
