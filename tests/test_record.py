"""procrl.identify's reader: plant records as historians and spreadsheets export them
(encodings, separators, date-times, units in the headers), their sampling as logged
(jitter, duplicates, gaps into segments), and every problem of a record said at once."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import run_main
from procrl.identification.command import cli
from procrl.identification.example import step_test, true_plant
from procrl.identification.record import MIN_SAMPLES, DataError, Record, check_record, read_csv

RECORDS = Path(__file__).parent / "data" / "records"


def _write(path: Path, text: str, *, encoding: str = "utf-8", prefix: bytes = b"") -> Path:
    """``text`` as the file's exact bytes (its line ends as written)."""
    path.write_bytes(prefix + text.encode(encoding))
    return path


def _timed(rows, header: str = "time,u,y") -> str:
    """A ``time,u,y`` CSV of ``(time, u, y)`` rows, each cell as given."""
    return "\n".join([header, *(",".join(str(c) for c in row) for row in rows)]) + "\n"


def _steps(n: int, *, time=None) -> list[tuple]:
    """``n`` rows of a step at row 5, at times ``time`` (else 0, 1, …)."""
    time = range(n) if time is None else time
    return [(t, 1.0 if k < 5 else 2.0, 0.1 * k) for k, t in enumerate(time)]


def test_a_time_column_in_minutes_and_the_units_in_the_headers() -> None:
    record = read_csv(RECORDS / "units.csv", time="time [min]", u="FIC101.OP (%)", y="Temp [°C]")
    assert (record.dt, record.time_unit, record.samples) == (0.5, "min", 12)
    assert (record.u_name, record.u_unit) == ("FIC101.OP (%)", "%")
    assert (record.y_name, record.y_unit) == ("Temp [°C]", "°C")
    assert record.u0 == 40.0 and record.first_move == 4 and record.y[-1] == 21.75
    assert record.segments == ((0, 12),) and record.notes == ()


def test_iso_date_times_with_a_space_are_seconds_from_the_first_row() -> None:
    record = read_csv(RECORDS / "historian.csv", time="Timestamp", u="FIC101.OP", y="FIC101.PV")
    assert (record.dt, record.time_unit, record.samples) == (2.0, "s", 12)
    assert (record.u_name, record.y_name, record.u_unit, record.y_unit) == (
        "FIC101.OP",
        "FIC101.PV",
        "",
        "",
    )
    np.testing.assert_array_equal(record.u[3:6], [40, 45, 45])


def test_iso_date_times_with_a_t_fractions_and_zone_offsets() -> None:
    """Rows alternate between +01:00 and Z, one instant every 0.5 s."""
    record = read_csv(RECORDS / "iso_offsets.csv", time="Time", u="OP", y="PV")
    assert (record.dt, record.time_unit, record.samples, record.notes) == (0.5, "s", 12, ())
    assert record.y[-1] == pytest.approx(1.1)


def test_utf8_with_a_bom_and_crlf_line_ends(tmp_path) -> None:
    text = _timed(_steps(12), header="time,Flow (m³/h),Temp [°C]").replace("\n", "\r\n")
    path = _write(tmp_path / "bom.csv", text, prefix=b"\xef\xbb\xbf")
    record = read_csv(path, u="Flow (m³/h)", y="Temp [°C]")
    assert (record.samples, record.dt, record.u_unit, record.y_unit) == (12, 1.0, "m³/h", "°C")
    assert record.notes == ()


@pytest.mark.parametrize(("encoding", "unit"), [("latin-1", "°C"), ("cp1252", "€/h")])
def test_a_latin1_or_cp1252_file_is_read_after_utf8_fails(tmp_path, encoding, unit) -> None:
    text = _timed(_steps(12), header=f"time,u,Cost [{unit}]")
    path = _write(tmp_path / "legacy.csv", text, encoding=encoding)
    record = read_csv(path, y=f"Cost [{unit}]")
    assert record.y_unit == unit and record.samples == 12
    assert record.notes == ("not UTF-8: read as cp1252 (encoding= names another)",)
    assert read_csv(path, y=f"Cost [{unit}]", encoding=encoding).notes == ()


def test_semicolons_and_decimal_commas_are_found_or_given() -> None:
    path = RECORDS / "semicolon.csv"
    columns = {"time": "Zeit [s]", "u": "Ventil (%)", "y": "Temp [°C]"}
    record = read_csv(path, **columns)
    assert (record.dt, record.time_unit, record.u_unit, record.y_unit) == (1.0, "s", "%", "°C")
    assert record.u0 == 12.5 and record.y[-1] == pytest.approx(21.1)
    assert record.notes == ("read with separator ';' and decimal mark ','",)
    given = read_csv(path, **columns, sep=";", decimal=",")
    np.testing.assert_array_equal(given.y, record.y)


def test_quoted_values_and_extra_columns() -> None:
    record = read_csv(RECORDS / "quoted.csv")
    assert (record.samples, record.dt, record.u0, record.y[-1]) == (12, 1.0, 1.5, 2.75)


def test_without_a_time_column_dt_gives_the_period(tmp_path) -> None:
    path = _write(tmp_path / "no_time.csv", "u,y\n" + "".join(f"{k // 6},{k}\n" for k in range(12)))
    record = read_csv(path, time=None, dt=0.2)
    assert (record.dt, record.samples, record.time_unit, record.segments) == (
        0.2,
        12,
        "",
        ((0, 12),),
    )


def test_jittering_time_stamps_are_read_at_the_median_period(tmp_path) -> None:
    time = 2.0 * np.arange(40) + np.tile([0.0, 0.5, 0.5, 0.0], 10)  # steps 2.5, 2, 1.5, 2
    path = _write(tmp_path / "jitter.csv", _timed(_steps(40, time=[f"{t:g}" for t in time])))
    record = read_csv(path)  # ±25 % of the period: within
    assert record.dt == 2.0 and record.samples == 40 and record.segments == ((0, 40),)
    assert record.notes == (
        "time steps jitter by up to 25.0 % of the median period 2 (step 2.5, line 3): read at "
        "that period",
    )
    with pytest.raises(DataError, match=r"20 time steps of 'time' not uniform.*\(lines 3, 5, 7"):
        read_csv(path, jitter=0.2)


def test_rows_repeated_whole_are_dropped_with_a_note(tmp_path) -> None:
    rows = _steps(20)
    rows[8:8] = [rows[7]]  # time and values again: line 10
    record = read_csv(_write(tmp_path / "twice.csv", _timed(rows)))
    assert record.samples == 20 and record.dt == 1.0 and record.segments == ((0, 20),)
    assert record.notes == ("1 duplicate row (time and values) dropped (line 10)",)


def test_empty_cells_split_the_record_into_segments(tmp_path) -> None:
    rows = _steps(30)
    rows[12] = (12, 2.0, "")
    rows[13] = (13, "", "")
    record = read_csv(_write(tmp_path / "empty.csv", _timed(rows)))
    assert record.segments == ((0, 12), (12, 28)) and record.samples == 28
    np.testing.assert_allclose(record.y[11:13], [1.1, 1.4])  # rows 11 and 14 side by side
    assert record.notes == (
        "1 empty cell in 'u' (line 15) read as gaps",
        "2 empty cells in 'y' (lines 14, 15) read as gaps",
        "the record splits at its gaps into 2 segments (starting line 16)",
    )


def test_a_missing_stretch_of_rows_splits_the_record(tmp_path) -> None:
    time = [*range(15), *range(19, 34)]  # rows 15 to 18 never logged
    record = read_csv(_write(tmp_path / "stretch.csv", _timed(_steps(30, time=time))))
    assert record.segments == ((0, 15), (15, 30)) and record.dt == 1.0
    assert record.notes == (
        "1 missing stretch of rows (time steps over 1.5 periods, before line 17)",
        "the record splits at its gaps into 2 segments (starting line 17)",
    )
    with pytest.raises(DataError, match=r"1 time step of 'time' not uniform.*\(line 17: 5\)"):
        read_csv(tmp_path / "stretch.csv", gap=6)  # 5 periods: neither one nor a gap


def test_a_piece_between_gaps_too_short_to_use_is_dropped(tmp_path) -> None:
    rows = _steps(40)
    rows[12], rows[18] = (12, "", 1.2), (18, "", 1.8)  # rows 13 to 17: five samples
    record = read_csv(_write(tmp_path / "short.csv", _timed(rows)))
    assert record.segments == ((0, 12), (12, 33)) and record.samples == 33
    assert "1 piece between gaps shorter than 10 samples dropped (line 15)" in record.notes


def test_a_historians_status_texts_are_gaps_counted_in_a_note(tmp_path) -> None:
    rows = _steps(40)
    for k, status in ((20, "Bad"), (21, "#N/A"), (22, "---"), (23, "I/O Timeout")):
        rows[k] = (k, 2.0, status)
    header = "Timestamp,FIC101.OP,FIC101.PV"
    rows = [(f"2024-05-01T08:{k // 60:02d}:{k % 60:02d}", u, y) for k, u, y in rows]
    path = _write(tmp_path / "historian.csv", _timed(rows, header=header))
    record = read_csv(path, time="Timestamp", u="FIC101.OP", y="FIC101.PV")
    assert record.segments == ((0, 20), (20, 36)) and record.dt == 1.0
    assert record.notes[0] == (
        "4 cells in 'FIC101.PV' not a number ('Bad', '#N/A', '---'; lines 22, 23, 24, …) read "
        "as gaps"
    )


def test_a_record_is_refused_once_with_every_problem(tmp_path) -> None:
    time = [*range(10), 8, 11, 12, 12, 14, 15.4, *range(16, 40)]
    rows = _steps(len(time), time=time)
    rows[13] = (12, 9.0, 1.3)  # the time of the row before, other values
    rows[30] = (30, "nan", 3.0)
    with pytest.raises(DataError) as refused:
        read_csv(_write(tmp_path / "bad.csv", _timed(rows)))
    message = str(refused.value)
    assert "\n" not in message and message.startswith("data=")
    for part in (
        "column 'u' holds 1 non-finite value (nan, line 32): leave such cells empty",
        "1 row where the time column 'time' does not increase (line 12): sort the rows by time",
        "1 row with the time of the row before, other values (line 15): keep one row per time",
        "2 time steps of 'time' not uniform, neither within ±25 % of the period 1 nor a gap over "
        "1.5 periods (lines 17, 18: 1.4): resample the record at one period, or widen jitter=",
    ):
        assert part in message, message


def test_check_record_names_every_problem_at_once() -> None:
    record = Record(u=np.r_[np.full(30, 5.0), 40.0], y=np.zeros(31), dt=1.0, source="r.csv")
    with pytest.raises(DataError) as refused:
        check_record(record, 0.0, 30.0)
    message = str(refused.value)
    assert message.startswith("data=r.csv: 31 samples; identification needs at least")
    assert f"at least {MIN_SAMPLES}" in message
    assert "first moves at sample 30 of 31" in message
    assert "1 sample of u outside the limits [0, 30] (first: sample 30, u = 40)" in message
    flat = Record(u=np.full(60, 5.0), y=np.zeros(60), dt=1.0)
    with pytest.raises(DataError, match="never moves"):
        check_record(flat, 0.0, 30.0)
    with pytest.raises(DataError, match="u_min must be the actuator's limit"):
        check_record(flat, "low", 30.0)


UNREADABLE = {
    "no file": (None, {}, "no such file"),
    "an empty file": (b"", {}, "is empty"),
    "a header only": (b"time,u,y\r\n\r\n", {}, "has a header but no rows"),
    "a row too long": (b"time,u,y\n0,1,2\n1,1,2,3,4\n", {}, "Expected 3 fields in line 3"),
    "not the encoding given": (b"time,u,y [\xb0C]\n0,1,2\n", {"encoding": "utf-8"}, "0xb0"),
    "no such encoding": (b"time,u,y\n0,1,2\n", {"encoding": "klingon"}, "not an encoding"),
    "no such separator": (b"time,u,y\n0,1,2\n", {"sep": ";;"}, "not a separator"),
    "a missing column": (
        b"time,FIC101.OP (%),y\n0,1,2\n",
        {"u": "FIC101.OP"},
        "no column 'FIC101.OP' for u ('FIC101.OP (%)'?) (columns: time, FIC101.OP (%), y): "
        "name the column with u=<its header>, in quotes where it has spaces or brackets "
        "('u=\"FIC101.OP (%)\"')",
    ),
    "neither a time column nor dt": (b"u,y\n0,1\n", {}, "or give the sampling period instead"),
    "a time that is no time": (b"time,u,y\n0,1,2\nlater,1,2\n", {}, "'later', line 3"),
    "an option out of range": (b"time,u,y\n0,1,2\n", {"jitter": 0.6, "min_segment": 1}, "; "),
}


@pytest.mark.parametrize("case", list(UNREADABLE), ids=list(UNREADABLE))
def test_a_file_that_cannot_be_read_is_one_data_error(case, tmp_path) -> None:
    content, options, expected = UNREADABLE[case]
    path = tmp_path / "record.csv"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(DataError) as refused:
        read_csv(path, **options)
    assert expected in str(refused.value) and "\n" not in str(refused.value)


def test_the_summary_holds_plain_python_values() -> None:
    record = read_csv(RECORDS / "iso_offsets.csv", time="Time", u="OP", y="PV")
    summary = record.summary()
    assert yaml.safe_load(yaml.safe_dump(summary)) == json.loads(json.dumps(summary))
    assert summary["segments"] == 1 and summary["units"] == {"u": "", "y": "", "time": "s"}
    assert summary["columns"] == {"u": "OP", "y": "PV"} and summary["dt"] == 0.5


@pytest.mark.slow
def test_the_command_identifies_a_historian_export(tmp_path, monkeypatch, capsys) -> None:
    """ISO time stamps, tags as headers, one ``Bad`` cell: two segments, exit 0."""
    u, y = step_test(true_plant("fopdt_fractional"), samples=400, noise=0.01, u0=5.0, y0=20.0)
    rows = [
        (f"2024-05-01T08:{k // 60 % 60:02d}:{k % 60:02d}+02:00", f"{a:.5g}", f"{b:.5g}")
        for k, (a, b) in enumerate(zip(u, y, strict=True))
    ]
    rows[300] = (rows[300][0], rows[300][1], "Bad")
    path = _write(tmp_path / "FIC101.csv", _timed(rows, header="Timestamp,FIC101.OP,FIC101.PV"))
    out = tmp_path / "out"
    argv = [f"data={path}", "time=Timestamp", "u=FIC101.OP", "y=FIC101.PV", f"out={out}"]
    code, output = run_main(cli, [*argv, "u_min=0", "u_max=100"], monkeypatch, capsys)
    assert code == 0, output
    data = json.loads((out / "identification.json").read_text())["data"]
    assert (data["segments"], data["samples"], data["dt"]) == (2, len(u) - 1, 1.0)
    assert data["columns"] == {"u": "FIC101.OP", "y": "FIC101.PV"}
