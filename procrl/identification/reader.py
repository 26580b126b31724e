"""A plant's CSV export read into columns: its encoding, separator and decimal mark, the
time column as numbers or ISO 8601 date-times, the input and output as numbers with the
cells a historian could not fill (empty, ``Bad``, ``#N/A``) marked as missing.

What is wrong with the cells is collected, not raised one at a time: a :class:`Table`
carries every problem and every note, for :func:`procrl.identification.record.read_csv`
to refuse the record once, with all of them, or to read it.
"""

from __future__ import annotations

import codecs
import csv
import difflib
import io
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

SEPARATORS = (",", ";", "\t")  # the candidates a header row is split by; ties: a comma
FALLBACK_ENCODINGS = ("cp1252", "latin-1")  # after UTF-8: Windows exports, then any byte
SHOWN = 3  # line numbers (and texts) quoted per problem: enough to find it in the file
_UNIT = re.compile(r"[\[(]\s*([^\[\]()]*?)\s*[\])]\s*$")  # "Temp [°C]", "FIC101.OP (%)"
_NAN = frozenset({"nan", "+nan", "-nan"})  # a number's text for "not a number"
_UTF16 = (codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)  # spreadsheets' "Unicode text"


class DataError(ValueError):
    """A record that cannot be identified: the message names the problem and the fix."""


@dataclass
class Table:
    """The chosen columns of a record, row by row as the file holds them, blank lines,
    rows without a time and rows repeated whole left out (each noted).

    ``time`` is None without a time column; ``u`` and ``y`` are NaN where a cell is
    empty or not a number; ``lines`` are the rows' line numbers in the file (its header
    on line 1, one line per row), for the messages; ``names`` and ``units``: each
    role's (``time``, ``u``, ``y``) header text and the unit in its brackets, or "".
    """

    time: np.ndarray | None
    u: np.ndarray
    y: np.ndarray
    lines: np.ndarray
    names: dict[str, str]
    units: dict[str, str]
    notes: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def at_lines(lines: np.ndarray) -> str:
    """``line 12`` or ``lines 12, 40, 41, …``: where to look in the file."""
    shown = ", ".join(str(int(k)) for k in lines[:SHOWN])
    return f"line{'s' * (len(lines) > 1)} {shown}{', …' * (len(lines) > SHOWN)}"


def count(n: int, noun: str, plural: str | None = None) -> str:
    """``1 row``, ``3 rows``."""
    return f"{n} {noun if n == 1 else plural or noun + 's'}"


def unit_of(header: str) -> str:
    """The unit a column's header ends in, in brackets or parentheses, else ""."""
    found = _UNIT.search(header)
    return found.group(1) if found else ""


def read_table(
    path: Path,
    columns: dict[str, str],
    *,
    time_optional: bool = False,
    encoding: str | None = None,
    sep: str | None = None,
    decimal: str | None = None,
) -> Table:
    """The ``columns`` (role -> header text: ``u``, ``y`` and, unless there is none,
    ``time``) of the CSV at ``path``; its time column left out where the file has none
    and ``time_optional`` (the period given). ``encoding``, ``sep`` and ``decimal`` None:
    found from the file (:func:`procrl.identification.record.read_csv`)."""
    notes: list[str] = []
    text = _decode(path, encoding, notes)
    sep = _separator(text, sep)
    decimal = _decimal(text, sep, decimal)
    if (sep, decimal) != (",", "."):
        notes.append(f"read with separator {sep!r} and decimal mark {decimal!r}")
    frame = _frame(path, text, sep)
    if time_optional and columns.get("time") not in frame.columns:
        columns = {role: name for role, name in columns.items() if role != "time"}
    _check_columns(path, list(frame.columns), columns)
    blank = (frame == "").all(axis=1).to_numpy()  # a blank line
    if blank.all():
        raise DataError(f"data={path} has a header but no rows: export the samples below it")
    rows = frame[~blank].reset_index(drop=True)
    units = {role: unit_of(name) for role, name in columns.items()}
    table = Table(None, np.empty(0), np.empty(0), np.flatnonzero(~blank) + 2, columns, units, notes)
    table.u = _values(rows[columns["u"]], decimal, columns["u"], table)
    table.y = _values(rows[columns["y"]], decimal, columns["y"], table)
    if "time" in columns:
        _read_time(rows[columns["time"]], decimal, columns["time"], table)
        _order(table)
    return table


def _decode(path: Path, encoding: str | None, notes: list[str]) -> str:
    if not path.is_file():
        raise DataError(f"data={path}: no such file; give the CSV of the record (data=<csv>)")
    raw = path.read_bytes()
    if encoding is None and raw.startswith(_UTF16):
        encoding = "utf-16"
    for name in (encoding,) if encoding else ("utf-8-sig", *FALLBACK_ENCODINGS):
        try:
            text = raw.decode(name).removeprefix("\ufeff")
        except LookupError:
            raise DataError(
                f"encoding={encoding} is not an encoding Python knows: give one such as "
                "utf-8, cp1252 or latin-1, or encoding=null to find it"
            ) from None
        except UnicodeDecodeError as error:
            if encoding is None:
                continue
            raise DataError(
                f"data={path} is not {encoding} text (byte 0x{raw[error.start]:02x} at "
                f"offset {error.start}): give its encoding (encoding=cp1252, latin-1, "
                "utf-16, …), or encoding=null to find it"
            ) from None
        if encoding is None and name in FALLBACK_ENCODINGS:
            notes.append(f"not UTF-8: read as {name} (encoding= names another)")
        if not text.strip():
            raise DataError(f"data={path} is empty; give a CSV with a header row and samples")
        return text
    raise AssertionError("latin-1 decodes any byte")


def _separator(text: str, sep: str | None) -> str:
    if sep is not None:
        sep = {"tab": "\t", "\\t": "\t"}.get(str(sep), str(sep))
        if len(sep) != 1 or sep in '"\r\n':
            raise DataError(f"sep={sep!r} is not a separator: give one character such as , or ;")
        return sep
    header = text.lstrip("\r\n").splitlines()[0]
    try:  # the candidate that splits the header row into the most fields, quotes kept
        widths = {s: len(next(csv.reader([header], delimiter=s))) for s in SEPARATORS}
    except csv.Error:
        return ","
    return max(SEPARATORS, key=widths.__getitem__)


def _decimal(text: str, sep: str, decimal: str | None) -> str:
    if decimal is None:  # "1,5" in values a ";" or a tab separates: a decimal comma
        body = text.lstrip("\r\n").partition("\n")[2]
        return "," if sep != "," and re.search(r"\d,\d", body) else "."
    if decimal not in (".", ","):
        raise DataError(f"decimal={decimal!r} is not a decimal mark: give . or ,")
    if decimal == sep:
        raise DataError(f"decimal={decimal!r} is the separator too: give sep= another one")
    return decimal


def _frame(path: Path, text: str, sep: str) -> pd.DataFrame:
    """Every cell as text, stripped (judged here one by one), one row per line."""
    try:
        with warnings.catch_warnings():  # a separator ending each row: the empty field dropped
            warnings.simplefilter("ignore", pd.errors.ParserWarning)
            frame = pd.read_csv(
                io.StringIO(text),
                sep=sep,
                dtype=str,
                keep_default_na=False,
                skip_blank_lines=False,  # each row keeps its line number
                skipinitialspace=True,
                index_col=False,
            )
    except (pd.errors.ParserError, pd.errors.EmptyDataError, csv.Error, ValueError) as error:
        reason = " ".join(str(error).split()).removeprefix("Error tokenizing data. C error: ")
        raise DataError(
            f"data={path} cannot be read as a table separated by {sep!r} ({reason}): give "
            "the separator (sep=) and one header row, each row with its columns"
        ) from None
    frame.columns = [str(name).strip() for name in frame.columns]
    frame = frame.loc[:, ~frame.columns.duplicated()]  # " a" beside "a": the first
    return frame.apply(lambda column: column.str.strip())


def _check_columns(path: Path, header: list[str], columns: dict[str, str]) -> None:
    missing = [(role, name) for role, name in columns.items() if name not in header]
    if not missing:
        return
    wrong, guesses = [], []
    for role, name in missing:
        bare = [h for h in header if _UNIT.sub("", h).strip() == name]  # its unit left out
        guess = bare[:1] or difflib.get_close_matches(name, header, n=1, cutoff=0.6)
        guesses += guess
        wrong.append(f"no column {name!r} for {role}" + "".join(f" ({g!r}?)" for g in guess))
    role = missing[0][0]
    instead = ", or give the sampling period instead (dt=<period>)" if role == "time" else ""
    raise DataError(
        f"data={path} has {' and '.join(wrong)} (columns: {', '.join(header)}): name the "
        f"column with {role}=<its header>, in quotes where it has spaces or brackets "
        f"('{role}=\"{(guesses or ['Temp [°C]'])[0]}\"'){instead}"
    )


def _numbers(cells: pd.Series, decimal: str) -> np.ndarray:
    text = cells.str.replace(",", ".", regex=False) if decimal == "," else cells
    numbers = pd.to_numeric(text, errors="coerce")
    return np.array(numbers.to_numpy(dtype=float, na_value=np.nan))  # a copy: writable


def _values(cells: pd.Series, decimal: str, name: str, table: Table) -> np.ndarray:
    """The cells as numbers, NaN where empty or a status text (each noted); a non-finite
    number (``nan``, ``inf``) is a problem: neither a gap nor a value is meant."""
    values = _numbers(cells, decimal)
    empty = (cells == "").to_numpy()
    nonfinite = cells.str.lower().isin(_NAN).to_numpy() | np.isinf(values)
    text = np.isnan(values) & ~empty & ~nonfinite
    if empty.any():
        table.notes.append(
            f"{count(int(empty.sum()), 'empty cell')} in {name!r} "
            f"({at_lines(table.lines[empty])}) read as gaps"
        )
    if text.any():
        words = ", ".join(repr(w) for w in list(dict.fromkeys(cells[text]))[:SHOWN])
        table.notes.append(
            f"{count(int(text.sum()), 'cell')} in {name!r} not a number ({words}; "
            f"{at_lines(table.lines[text])}) read as gaps"
        )
    if nonfinite.any():
        table.problems.append(
            f"column {name!r} holds {count(int(nonfinite.sum()), 'non-finite value')} "
            f"({cells[nonfinite].iloc[0]}, {at_lines(table.lines[nonfinite])}): leave such "
            "cells empty to read them as gaps, or fill them"
        )
    values[nonfinite] = np.nan
    return values


def _read_time(cells: pd.Series, decimal: str, name: str, table: Table) -> None:
    """``table.time`` from numbers, or from ISO 8601 date-times as seconds from the
    first (each one's offset applied; those without one in one zone) where more cells
    read so; a row without a time is dropped (noted), a cell that is neither is a
    problem."""
    empty = (cells == "").to_numpy()
    time = _numbers(cells, decimal)
    read = np.isfinite(time)
    if not read[~empty].all():
        moments = pd.to_datetime(cells.where(~empty), format="ISO8601", utc=True, errors="coerce")
        dated = moments.notna().to_numpy()
        if dated.sum() > read.sum():
            seconds = (moments[dated] - moments[dated].iloc[0]) / pd.Timedelta(seconds=1)
            read, time = dated, np.full(len(cells), np.nan)
            time[read] = seconds.to_numpy(dtype=float)
            table.units["time"] = "s"
    unreadable = ~read & ~empty
    if unreadable.any():
        table.problems.append(
            f"{count(int(unreadable.sum()), 'cell')} of the time column {name!r} neither "
            f"a number nor an ISO 8601 date-time ({cells[unreadable].iloc[0]!r}, "
            f"{at_lines(table.lines[unreadable])}): name the time column (time=), its "
            "cells numbers or date-times such as 2024-05-01 08:00:00"
        )
    if empty.any():
        table.notes.append(
            f"{count(int(empty.sum()), 'row')} without a time dropped "
            f"({at_lines(table.lines[empty])})"
        )
    table.time, table.u, table.y = time[read], table.u[read], table.y[read]
    table.lines = table.lines[read]


def _order(table: Table) -> None:
    """Drop each row that repeats the row before it whole, time and values; a time that
    goes back or repeats with other values is a problem."""

    def repeats(a: np.ndarray) -> np.ndarray:
        return (a[1:] == a[:-1]) | (np.isnan(a[1:]) & np.isnan(a[:-1]))

    drop = np.r_[False, repeats(table.time) & repeats(table.u) & repeats(table.y)]
    if drop.any():
        table.notes.append(
            f"{count(int(drop.sum()), 'duplicate row')} (time and values) dropped "
            f"({at_lines(table.lines[drop])})"
        )
        table.time, table.u, table.y = table.time[~drop], table.u[~drop], table.y[~drop]
        table.lines = table.lines[~drop]
    steps, name = np.diff(table.time), table.names["time"]
    for wrong, what, fix in (
        (steps < 0, f"where the time column {name!r} does not increase", "sort the rows by time"),
        (steps == 0, "with the time of the row before, other values", "keep one row per time"),
    ):
        if wrong.any():
            rows = count(int(wrong.sum()), "row")
            table.problems.append(f"{rows} {what} ({at_lines(table.lines[1:][wrong])}): {fix}")
