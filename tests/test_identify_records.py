"""procrl.identify on generated records, as a plant exports them: FOPDT and second-order
processes of either sign, dead times of 0-20 samples, noise of 0-20 % of the output's
span, 100 to 100 000 samples, in the CSV layouts spreadsheets and historians write, and
with the faults they carry. Each is identified (exit 0, its files, the static gain
within 10 %) or refused (exit 2, one line, nothing written); never a traceback."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from datetime import datetime, timedelta

import numpy as np
import pytest

from conftest import run_apart
from procrl.identification.command import cli
from procrl.identification.models import LagModel

U_MIN, U_MAX = -10.0, 30.0
U0 = 5.0
REFUSED = {"short", "flat", "outside", "nan"}  # the faults no record survives
FILES = ("plant/identified.yaml", "identification.json", "fit.png")


@dataclass(frozen=True)
class Case:
    """One generated record: the process ``gain e^(-dead s) / Π(τ s + 1)`` [samples],
    its length, noise (share of the output's span), CSV layout and fault."""

    samples: int
    gain: float
    taus: tuple[float, ...]
    dead: float
    noise: float
    layout: str = "plain"
    fault: str | None = None
    model: str = "fopdt"
    seed: int = 0

    @property
    def name(self) -> str:
        order = "fopdt" if len(self.taus) == 1 else "second"
        fault = f"-{self.fault}" if self.fault else ""
        return f"{self.seed:02d}-{order}-{self.samples}-{self.layout}{fault}"


def generated_cases() -> list[Case]:
    """Thirty-six records drawn from one seed: mostly short, two long; the layouts and
    faults in turn, each on a random process."""
    rng = np.random.default_rng(2024)
    layouts = ["plain", "iso", "semicolon", "bom", "extra", "crlf", "units"]
    faults = [None, "gap", "duplicates", "jitter", "text", "skip", "short", "flat", "outside"]
    faults += [None, "nan", None]
    cases = []
    for i in range(36):
        samples = int(rng.choice([100, 200, 400, 800, 1500, 3000]))
        samples = {12: 20_000, 33: 100_000}.get(i, samples)
        second = i % 3 == 1
        tau = float(rng.uniform(2.0, 4.0 if samples <= 200 else 25.0))
        taus = (tau, float(rng.uniform(0.2, 0.5)) * tau) if second else (tau,)
        most = min(20.0, 0.7 * samples / 5 - 2, 3 * tau)  # within the profiled dead times
        dead = float(rng.choice([0.0, rng.uniform(0.0, most), round(rng.uniform(0.0, most))]))
        noise = float(rng.uniform(0.0, 0.2 if samples >= 800 else 0.05)) if i % 5 else 0.0
        if i in (3, 14, 24):  # the noisiest: 20 % of the span on records long enough for it
            noise, samples = 0.2, max(samples, 1500)
        gain = float(rng.choice([-1.0, 1.0]) * np.exp(rng.uniform(np.log(0.2), np.log(5.0))))
        cases.append(
            Case(
                samples=samples,
                gain=gain,
                taus=taus,
                dead=dead,
                noise=noise,
                layout=layouts[i % len(layouts)],
                fault=faults[i % len(faults)],
                model="fopdt"
                if samples > 10_000 or i % 4 == 3
                else ("fopdt", "auto", "sopdt")[i % 4],
                seed=i,
            )
        )
    return cases


def simulate(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """``(u, y)``: the input held at random levels long enough to settle, from rest at
    ``U0``, and the process's noisy output around 50."""
    rng = np.random.default_rng(case.seed)
    samples = 30 if case.fault == "short" else case.samples
    hold = int(np.clip(4 * (sum(case.taus) + case.dead), 10, max(samples // 5, 10)))
    u = np.repeat(rng.uniform(0.0, 18.0, -(-samples // hold)), hold)[:samples]
    u[:hold] = U0
    if case.fault == "flat":
        u[:] = U0
    if case.fault == "outside":
        u[samples // 2 : samples // 2 + hold] = U_MAX + 5.0
    model = LagModel(gain=case.gain, time_constants=case.taus, dead_time=case.dead, dt=1.0)
    clean = 50.0 + model.simulate(u - U0)
    span = max(float(np.ptp(clean)), 1e-9)
    return u, clean + rng.normal(0.0, case.noise * span, samples)


def rows(case: Case, u: np.ndarray, y: np.ndarray) -> tuple[list[list[str]], list[str], float]:
    """The cells of the record as text, row by row, the options that name its columns
    and the sampling period [its time unit]."""
    rng = np.random.default_rng(case.seed + 1000)
    dt = 2.0 if case.layout == "iso" else 1.0
    time = dt * np.arange(u.size, dtype=float)
    if case.fault == "jitter":
        time += dt * rng.uniform(-0.1, 0.1, u.size)
    comma = case.layout == "semicolon"

    def number(value: float) -> str:
        text = f"{value:.7g}"
        return text.replace(".", ",") if comma else text

    start = datetime(2024, 5, 1, 8, 0, 0)
    stamps = (
        [(start + timedelta(seconds=float(t))).isoformat(sep=" ") for t in time]
        if case.layout == "iso"
        else [number(round(t, 3)) for t in time]
    )
    table = [[s, number(a), number(b)] for s, a, b in zip(stamps, u, y, strict=True)]
    header, args = ["time", "u", "y"], []
    if case.layout == "iso":
        header[0] = "timestamp"
        args.append("time=timestamp")
    if case.layout == "units":
        header = ["Time [s]", "FIC101.OP (%)", "TI101.PV [°C]"]
        args += ['time="Time [s]"', 'u="FIC101.OP (%)"', 'y="TI101.PV [°C]"']
    if case.layout == "extra":
        header = ["time", "status", "u", "setpoint", "y", "comment"]
        table = [[r[0], "Good", r[1], "55.0", r[2], "ok"] for r in table]
    return [header, *faulted(case, table, rng)], args, dt


def faulted(case: Case, table: list[list[str]], rng) -> list[list[str]]:
    """The rows with the case's fault: empty cells, repeated rows, missing rows, status
    texts or a ``nan`` in the middle of the record."""
    n = len(table)
    middle = int(rng.integers(n // 3, n // 2))
    columns = range(1, len(table[0]))
    if case.fault == "gap":  # a stretch of empty cells
        for row in table[middle : middle + 15]:
            row[1:] = [""] * len(columns)
    if case.fault == "text":  # a historian's status where it had no value
        for k, word in enumerate(["Bad", "#N/A", "---", "Bad"]):
            table[middle + 10 * k][-1] = word
    if case.fault == "nan":
        table[middle][-1] = "nan"
    if case.fault == "skip":  # rows missing: the time steps over them
        table = table[:middle] + table[middle + 20 :]
    if case.fault == "duplicates":
        for k in sorted(rng.choice(n - 1, 5, replace=False), reverse=True):
            table.insert(int(k), list(table[int(k)]))
    return table


def write_record(folder, case: Case):
    """The case's CSV in its layout, and the options that read it."""
    u, y = simulate(case)
    table, args, _ = rows(case, u, y)
    separator = ";" if case.layout == "semicolon" else ","
    ending = "\r\n" if case.layout == "crlf" else "\n"
    path = folder / f"{case.name}.csv"
    text = ending.join(separator.join(cells) for cells in table) + ending
    path.write_text(text, encoding="utf-8-sig" if case.layout == "bom" else "utf-8", newline="")
    return path, args


def run_cli(argv, monkeypatch, capsys) -> tuple[int, str, str]:
    """procrl.identify in process, as the shell starts it: exit status, stdout, stderr."""
    return run_apart(cli, argv, monkeypatch, capsys)


CASES = generated_cases()


def test_the_generated_records_span_what_the_brief_asks() -> None:
    assert len(CASES) >= 30 and sum(c.samples > 10_000 for c in CASES) == 2
    assert min(c.samples for c in CASES) == 100 and max(c.samples for c in CASES) == 100_000
    assert {c.gain > 0 for c in CASES} == {True, False}
    assert {len(c.taus) for c in CASES} == {1, 2}
    assert max(c.dead for c in CASES) > 10 and min(c.dead for c in CASES) == 0
    assert max(c.noise for c in CASES) > 0.15 and min(c.noise for c in CASES) == 0
    assert {c.layout for c in CASES} >= {"plain", "iso", "semicolon", "bom", "extra", "crlf"}
    assert {c.fault for c in CASES} >= {"gap", "duplicates", "jitter", "text", *REFUSED}


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_a_generated_record_is_identified_or_refused_in_one_line(
    case, tmp_path, monkeypatch, capsys
) -> None:
    path, args = write_record(tmp_path, case)
    out = tmp_path / "out"
    argv = [f"data={path}", f"u_min={U_MIN:g}", f"u_max={U_MAX:g}", f"model={case.model}"]
    code, stdout, stderr = run_cli([*argv, *args, f"out={out}"], monkeypatch, capsys)
    assert "Traceback" not in stdout + stderr
    if case.fault in REFUSED:
        assert code == 2, stdout + stderr
        assert stderr.count("\n") == 1 and stderr.startswith("procrl.identify: "), stderr
        assert not out.exists()
        return
    assert code == 0, stderr
    assert all((out / name).is_file() for name in FILES)
    gain = json.loads((out / "identification.json").read_text())["parameters"]["gain"]
    assert math.isclose(gain, case.gain, rel_tol=0.1), (gain, case)
