"""A plant's measured record, read from a CSV as plants and spreadsheets export it and
checked before any fitting: the input ``u`` and the output ``y`` at one sampling period,
in segments between the gaps of the log.

The file's encoding, separator, columns and time stamps are read by
:mod:`procrl.identification.reader`; here its time steps are judged (jitter read at the
median period, gaps found), the record split at its gaps, and every problem that makes
it unusable said at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from procrl.identification.reader import DataError, Table, at_lines, count, read_table

MIN_SAMPLES = 50  # fewer cannot hold a step and its settling for three or four parameters
UNIFORM_TOLERANCE = 1e-3  # relative deviation of a time step still read as exactly one period
JITTER = 0.25  # relative deviation of a time step still read as one period (a logger's jitter)
GAP = 1.5  # a time step longer than this many periods: rows are missing there
MIN_SEGMENT = 10  # samples between two gaps too few to use: shorter than any settling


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
            "dt": float(self.dt),
            "duration": float(self.dt * self.samples),
            "initial_u": self.u0,
            "initial_y_mean": self.y0,
            "u": {"min": float(self.u.min()), "max": float(self.u.max())},
            "y": {"min": float(self.y.min()), "max": float(self.y.max())},
            "input_moves": int(np.count_nonzero(np.diff(self.u))),
            "segments": len(self.runs),
            "columns": {"u": self.u_name, "y": self.y_name},
            "units": {"u": self.u_unit, "y": self.y_unit, "time": self.time_unit},
            "notes": list(self.notes),
        }


def read_csv(
    path: str | Path,
    *,
    time: str | None = "time",
    u: str = "u",
    y: str = "y",
    dt: float | None = None,
    encoding: str | None = None,
    sep: str | None = None,
    decimal: str | None = None,
    jitter: float = JITTER,
    gap: float = GAP,
    min_segment: int = MIN_SEGMENT,
) -> Record:
    """The columns ``time`` (or the period ``dt``), ``u`` and ``y`` of a CSV with a header.

    A column is named by its header's text; a unit in brackets or parentheses at its end
    (``Temp [°C]``, ``FIC101.OP (%)``) is the record's. On the command line hydra takes
    such a name quoted inside the shell's quotes: ``'y="Temp [°C]"' 'u="FIC101.OP (%)"'``
    (a plain tag, ``u=FIC101.OP``, needs none).

    The time column holds numbers [its header's unit] or ISO 8601 date-times (``T`` or a
    space, fractional seconds, an offset such as ``+01:00`` or ``Z``), read as seconds
    from the first row. Without one (``time`` null, or no such column) ``dt`` is the
    period; beside one it must agree with it. With ``P`` the median positive time step:
    a step within ``±max(jitter, UNIFORM_TOLERANCE)·P`` of ``P`` is one period (noted
    where one is off by more than ``UNIFORM_TOLERANCE``); a step over ``gap·P`` is a gap
    (rows missing); any other step, a time that goes back, or a time repeated with other
    values is a problem. A row repeated whole is dropped, noted. An empty cell in ``u``
    or ``y``, or one that is not a number (a historian's ``Bad``, ``#N/A``, ``---``), is
    a gap too, noted; ``nan`` or ``inf`` as a value is a problem. The gaps split the
    record into :attr:`Record.segments`; one shorter than ``min_segment`` is dropped.

    Parameters
    ----------
    encoding : str or None
        The file's; None: UTF-8 (a BOM or none; UTF-16 with its BOM), else cp1252, else
        latin-1.
    sep, decimal : str or None
        The separator (``tab`` for a tab) and the decimal mark; None: the one of ``,``
        ``;`` and tab that splits the header row most, and a decimal comma where ``;`` or
        a tab separates values written ``1,5``.

    Raises
    ------
    DataError
        Where the record cannot be used: one line with every problem (its count, the
        first lines of the file it is on) and its fix.
    """
    path = Path(path)
    _check_options(dt, jitter, gap, min_segment)
    if time is None and dt is None:
        raise DataError("time=null needs the sampling period: give dt=<period>")
    columns = {"u": _column(u, "u"), "y": _column(y, "y")}
    columns |= {"time": _column(time, "time")} if time is not None else {}
    table = read_table(
        path, columns, time_optional=dt is not None, encoding=encoding, sep=sep, decimal=decimal
    )
    if table.time is None:
        period, gaps = float(dt), np.zeros(max(table.u.size - 1, 0), dtype=bool)
    else:
        period, gaps = sampling(table, dt, jitter, gap)
    u_kept, y_kept, segments, _ = split_at_gaps(table, gaps, int(min_segment))
    if table.problems:  # with what was read around them: an empty column explains a gap
        read = f" (read: {'; '.join(table.notes)})" if table.notes else ""
        raise DataError(f"data={path}: " + "; ".join(table.problems) + read)
    names = {f"{role}_name": name for role, name in table.names.items() if role != "time"}
    units = {f"{role}_unit": unit for role, unit in table.units.items()}
    return Record(
        u_kept, y_kept, period, path.name, segments, **names, **units, notes=tuple(table.notes)
    )


def _column(value: object, role: str) -> str:
    if value is None or not str(value).strip():
        raise DataError(f"{role}= must name a column of the record (its header's text)")
    return str(value).strip()  # hydra reads u=1 as a number: the header "1" is meant


def _number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _check_options(dt: object, jitter: object, gap: object, min_segment: object) -> None:
    wrong = []
    if dt is not None and not (_number(dt) and dt > 0):
        wrong.append(f"dt must be a sampling period > 0, got {dt!r}")
    if not (_number(jitter) and 0 <= jitter < 0.5):
        wrong.append(f"jitter must be a fraction of the period in [0, 0.5), got {jitter!r}")
    elif not (_number(gap) and gap > 1 + jitter):
        wrong.append(f"gap must exceed 1 + jitter = {1 + jitter:g} periods, got {gap!r}")
    if not (_number(min_segment) and min_segment == int(min_segment) >= 2):
        wrong.append(f"min_segment must be a whole number of samples >= 2, got {min_segment!r}")
    if wrong:
        raise DataError("; ".join(wrong))


def sampling(table: Table, dt: float | None, jitter: float, gap: float) -> tuple[float, np.ndarray]:
    """The period of ``table.time`` and which of its steps are gaps; the steps that are
    neither a period nor a gap, and a ``dt`` that disagrees with the period, are its
    problems (those that do not advance are the reader's)."""
    name = table.names["time"]
    steps, after = np.diff(table.time), table.lines[1:]
    if not (steps > 0).any():
        return 1.0, np.zeros(steps.size, dtype=bool)  # too short: check_record says so
    period = float(f"{np.median(steps[steps > 0]):.12g}")  # no float noise of the stamps
    deviation = np.abs(steps / period - 1)
    one = deviation <= max(jitter, UNIFORM_TOLERANCE)
    gaps = steps > gap * period
    odd = (steps > 0) & ~one & ~gaps
    unit = f" {table.units['time']}" if table.units.get("time") else ""
    if odd.any():
        table.problems.append(
            f"{count(int(odd.sum()), 'time step')} of {name!r} not uniform, neither within "
            f"±{100 * jitter:g} % of the period {period:g}{unit} nor a gap over {gap:g} periods "
            f"({at_lines(after[odd])}: {steps[odd][0]:g}): resample the record at one "
            "period, or widen jitter="
        )
    worst = int(np.argmax(np.where(one, deviation, -1.0)))
    if one[worst] and deviation[worst] > UNIFORM_TOLERANCE:
        table.notes.append(
            f"time steps jitter by up to {100 * deviation[worst]:.1f} % of the median period "
            f"{period:g}{unit} (step {steps[worst]:g}, line {after[worst]}): read at that period"
        )
    if gaps.any():
        table.notes.append(
            f"{count(int(gaps.sum()), 'missing stretch', 'missing stretches')} of rows "
            f"(time steps over {gap:g} periods, before {at_lines(after[gaps])})"
        )
    tolerance = jitter if deviation[worst] > UNIFORM_TOLERANCE else UNIFORM_TOLERANCE
    if dt is not None and not math.isclose(dt, period, rel_tol=tolerance):
        table.problems.append(
            f"dt={dt} disagrees with the time column {name!r} (step {period:g}): drop dt=, "
            "or time=null to use dt"
        )
    return period, gaps


def split_at_gaps(
    table: Table, gaps: np.ndarray, min_segment: int
) -> tuple[np.ndarray, np.ndarray, tuple[tuple[int, int], ...], np.ndarray]:
    """The samples of the pieces between gaps (a time step ``gaps``, a row without both
    values) at least ``min_segment`` long, their ``[start, stop)`` among them, and the
    rows of the table they are."""
    valid = np.isfinite(table.u) & np.isfinite(table.y)
    piece = np.cumsum(np.r_[True, gaps | ~valid[:-1]])[valid]  # rising: in order
    _, first, length = np.unique(piece, return_index=True, return_counts=True)
    long, lines = length >= min_segment, table.lines[valid]
    if not long.all():
        table.notes.append(
            f"{count(int((~long).sum()), 'piece')} between gaps shorter than {min_segment} "
            f"samples dropped ({at_lines(lines[first[~long]])})"
        )
    if long.sum() > 1:
        table.notes.append(
            f"the record splits at its gaps into {int(long.sum())} segments (starting "
            f"{at_lines(lines[first[long][1:]])})"
        )
    if not long.any():
        table.problems.append(
            f"no {min_segment} samples in a row with both {table.names['u']!r} and "
            f"{table.names['y']!r} and no gap ({count(valid.size, 'row')}, {int(valid.sum())} "
            "with both values): record a stretch without gaps"
        )
    keep = np.repeat(long, length)
    stops = np.cumsum(length[long])
    segments = tuple((int(b - n), int(b)) for b, n in zip(stops, length[long], strict=True))
    rows = np.flatnonzero(valid)[keep]
    return table.u[rows], table.y[rows], segments, rows


def check_record(record: Record, u_min: float, u_max: float) -> None:
    """Refuse a record that cannot identify a model, with every reason at once: too
    short, an input that never moves or first moves too late, or one outside the
    actuator limits ``[u_min, u_max]``."""
    limits = (("u_min", u_min), ("u_max", u_max))
    wrong = [
        f"{k} must be the actuator's limit (a number), got {v!r}"
        for k, v in limits
        if not _number(v)
    ]
    if wrong or not u_min < u_max:
        raise DataError("; ".join(wrong) or f"u_min = {u_min} must be below u_max = {u_max}")
    n, problems = record.samples, []
    if n < MIN_SAMPLES:
        problems.append(
            f"{n} samples; identification needs at least {MIN_SAMPLES}: record longer, "
            "through the steps and their settling"
        )
    if n and float(np.ptp(record.u)) <= 1e-9 * max(abs(u_max - u_min), 1.0):
        problems.append(
            f"the input {record.u0:g} never moves (no excitation): record a step test or "
            "operating data where the input changes"
        )
    elif n and record.first_move >= n - MIN_SAMPLES // 5:
        problems.append(
            f"the input first moves at sample {record.first_move} of {n}, too late to see "
            "the response; record longer after the step"
        )
    outside = np.flatnonzero((record.u < u_min) | (record.u > u_max))
    if outside.size:
        k = int(outside[0])
        problems.append(
            f"{count(outside.size, 'sample')} of u outside the limits [{u_min:g}, {u_max:g}] "
            f"(first: sample {k}, u = {record.u[k]:g}): give the actuator's real limits "
            "(u_min=, u_max=)"
        )
    if problems:
        raise DataError(f"data={record.source}: " + "; ".join(problems))
