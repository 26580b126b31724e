"""procrl.identify: the models it fits, the fit on known processes, its uncertainty, the
refusals of bad data, and the printed command that trains on what it wrote."""

from __future__ import annotations

import json
import math
import shlex
import subprocess
import sys

import numpy as np
import pytest
import yaml
from scipy.signal import lfilter

from conftest import run_main
from procrl.identification.command import cli
from procrl.identification.example import simulate, step_test, true_plant, write_csv
from procrl.identification.fit import NEGLIGIBLE_LAG, identify
from procrl.identification.models import LagModel
from procrl.identification.record import MIN_SAMPLES, Record


def steps(samples: int = 600, hold: int = 40, seed: int = 0) -> np.ndarray:
    """An input held at random levels, at rest (5) first."""
    levels = np.random.default_rng(seed).uniform(0.0, 14.0, size=-(-samples // hold))
    u = np.repeat(levels, hold)[:samples]
    u[:hold] = 5.0
    return u


@pytest.mark.parametrize("dead_time", [0.0, 1.0, 2.4, 3.75])
def test_the_sampled_fopdt_is_the_continuous_step_response_at_the_samples(dead_time) -> None:
    model = LagModel(gain=0.5, time_constants=(6.0,), dead_time=dead_time, dt=1.0)
    t = np.arange(40.0)
    expected = 0.5 * (1 - np.exp(-np.maximum(t - dead_time, 0.0) / 6.0))
    np.testing.assert_allclose(model.simulate(np.ones(40)), expected, atol=1e-12)


def test_the_sampled_sopdt_is_the_continuous_step_response_at_the_samples() -> None:
    model = LagModel(gain=2.0, time_constants=(5.0, 2.0), dead_time=1.5, dt=0.5)
    t = 0.5 * np.arange(60) - 1.5
    shape = 1 - (5.0 * np.exp(-t / 5.0) - 2.0 * np.exp(-t / 2.0)) / 3.0
    np.testing.assert_allclose(
        model.simulate(np.ones(60)), 2.0 * np.where(t > 0, shape, 0.0), atol=1e-12
    )


def test_a_noiseless_discrete_fopdt_is_identified_exactly() -> None:
    u = steps()
    y = 1.0 + lfilter([0, 0, 0, 0.05], [1, -0.86], u - 5.0)  # 0.05 z^-3 / (1 - 0.86 z^-1)
    fit = identify(Record(u=u, y=y, dt=1.0))
    model = fit.model
    assert model.gain == pytest.approx(0.05 / 0.14, rel=1e-9)
    assert model.time_constants[0] == pytest.approx(-1 / math.log(0.86), rel=1e-9)
    assert model.dead_time == 2.0 and not fit.fractional  # z^-3: two periods and the hold
    assert fit.y0 == pytest.approx(1.0, abs=1e-9)
    assert fit.fit_estimation > 99.9999 and fit.fit_validation > 99.9999
    num, den, delay = model.discrete()
    np.testing.assert_allclose([num[1], *den], [0.05, 1.0, -0.86], atol=1e-12)
    assert delay == 2


def test_a_continuous_fopdt_with_a_fractional_dead_time_within_its_errors() -> None:
    plant = true_plant("fopdt_fractional")  # 0.35 e^{-2.5 s} / (7 s + 1)
    u, y = step_test(plant, noise=0.01, seed=3)
    fit = identify(Record(u=u, y=y, dt=1.0))
    assert fit.fractional
    found = (fit.model.gain, fit.model.time_constants[0], fit.model.dead_time)
    assert found == pytest.approx((0.35, 7.0, 2.5), rel=0.03)
    for name, true, value in zip(
        ("gain", "time_constant", "dead_time"), (0.35, 7.0, 2.5), found, strict=True
    ):
        assert abs(value - true) < 4 * fit.std[name], name
    assert fit.fit_validation > 95


def test_a_second_order_process_fitted_by_an_fopdt_keeps_its_gain() -> None:
    plant = true_plant("second_order_zero")
    u, y = step_test(plant, noise=0.01, seed=1)
    fopdt = identify(Record(u=u, y=y, dt=1.0))
    assert fopdt.model.gain == pytest.approx(plant.steady_state_gain, rel=0.05)
    assert fopdt.fit_validation >= 90
    best = identify(Record(u=u, y=y, dt=1.0), kind="auto")
    assert best.fit_validation >= fopdt.fit_validation  # the better held-out fit is chosen


def _lag_record(gain: float, lags: tuple, dead_time: float, seed: int) -> Record:
    """A step test of ``gain e^{-θ s} / Π(τ s + 1)``: 25 levels held 40 samples, noise of
    2 % of the output's swing."""
    model = LagModel(gain=gain, time_constants=lags, dead_time=dead_time, dt=1.0)
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-0.5, 0.5, 25), 40)
    u[:40] = 0.0
    clean = model.simulate(u)
    return Record(u=u, y=clean + rng.normal(0.0, 0.02 * np.ptp(clean), u.size), dt=1.0)


def test_auto_reads_a_negligible_second_lag_as_an_fopdt_with_its_dead_time_pinned() -> None:
    """An FOPDT (θ = 6) whose two-lag fit has a second lag of 0.05 samples and a held-out
    fit better in the third decimal: auto keeps the FOPDT, whose dead time is exact."""
    record = _lag_record(2.0, (10.0,), 6.0, seed=0)
    sopdt, fopdt = identify(record, kind="sopdt"), identify(record, kind="fopdt")
    assert sopdt.model.time_constants[1] < NEGLIGIBLE_LAG
    assert sopdt.fit_validation > fopdt.fit_validation  # the held-out fit alone: sopdt
    best = identify(record, kind="auto")
    assert best.model.kind == "fopdt" and best.model.dead_time == pytest.approx(6.0, abs=1e-6)
    assert best.std["dead_time"] < 0.5


def test_auto_keeps_a_second_lag_the_record_shows() -> None:
    best = identify(_lag_record(1.0, (6.0, 3.0), 2.0, seed=0), kind="auto")
    assert best.model.kind == "sopdt"
    assert best.model.time_constants[1] == pytest.approx(3.0, rel=0.3)


@pytest.mark.slow
def test_the_gains_two_sigma_interval_holds_the_true_gain_in_90_to_99_percent() -> None:
    """Fifty seeded noisy records of one FOPDT (seconds): the standard errors are
    calibrated, not only small."""
    plant = true_plant("fopdt_fractional")
    inside = []
    for seed in range(50):
        u, y = step_test(plant, samples=400, hold=40, noise=0.02, seed=100 + seed)
        fit = identify(Record(u=u, y=y, dt=1.0), validation_fraction=0.0)
        inside.append(abs(fit.model.gain - 0.35) <= 2 * fit.std["gain"])
    assert 45 <= sum(inside) <= 49


def _record(tmp_path, name="record.csv", u=None, y=None, time=None):
    u = steps() if u is None else u
    y = 0.1 * simulate(true_plant("fopdt_fractional"), u - 5.0) if y is None else y
    path = write_csv(tmp_path / name, u, y)
    if time is not None:  # rewrite the time column
        rows = path.read_text().splitlines()
        body = [f"{t:g},{r.split(',', 1)[1]}" for t, r in zip(time, rows[1:], strict=True)]
        path.write_text("\n".join([rows[0], *body]) + "\n")
    return path


def _identify(tmp_path, monkeypatch, capsys, *args):
    out = tmp_path / "out"
    code, output = run_main(cli, [*args, f"out={out}"], monkeypatch, capsys)
    return code, output, out


def test_the_command_writes_the_plant_the_report_and_the_figure(
    tmp_path, monkeypatch, capsys
) -> None:
    u, y = step_test(true_plant("fopdt_fractional"), noise=0.01, seed=0, u0=5.0, y0=2.0)
    data = write_csv(tmp_path / "step.csv", u, y)
    code, output, out = _identify(
        tmp_path,
        monkeypatch,
        capsys,
        f"data={data}",
        "u_min=-10",
        "u_max=30",
        "setpoint.low=0",
        "setpoint.high=4",
    )
    assert code == 0, output
    report = json.loads((out / "identification.json").read_text())
    assert report["operating_point"]["u"] == 5.0
    assert report["operating_point"]["y"] == pytest.approx(2.0, abs=0.02)
    assert report["parameters"]["gain"] == pytest.approx(0.35, rel=0.02)
    assert report["fit_percent"]["validation"] > 90
    assert report["simc_pi"]["kp"] > 0 and report["simc_pi"]["ki"] > 0
    plant = yaml.safe_load((out / "plant" / "identified.yaml").read_text())
    assert (plant["u_min"], plant["u_max"]) == (-15.0, 25.0)  # in deviations from u = 5
    low, high = plant["randomize"]["gain"]
    # the dead time is told apart from its neighbours (σ ≪ 1 sample): no whole-sample shift
    assert low < 1 < high and plant["randomize"]["delay"] == [0, 0]
    assert plant["identification"] == str(out / "identification.json")
    assert (out / "fit.png").stat().st_size > 10_000
    command = output.strip().splitlines()[-1]
    assert command.startswith("python -m procrl.train ")
    words = shlex.split(command)
    assert words[3:] == [f"plant={out / 'plant' / 'identified.yaml'}"]  # by its path, anywhere
    structure = yaml.safe_load(
        (out / "plant_structure" / "identified_internal_model.yaml").read_text()
    )
    full = out / "plant_structure" / "identified_internal_model_full.yaml"  # the same
    assert yaml.safe_load(full.read_text()) == structure
    # trained on the raw mismatch, shipped with it filtered; the trim's band on the PV's span
    assert structure == {
        "defaults": ["/structure/internal_model_full_schema@_here_", "_self_"],  # every key
        "trim_band": 0.016,
        "mismatch_filter": 1.0,
        "training_mismatch_filter": 0.0,
    }
    setpoints = yaml.safe_load((out / "plant_setpoints" / "identified.yaml").read_text())
    assert setpoints == {"low": 0.0, "high": 4.0, "integer": False}  # the record's units
    assert plant["operating_point"]["u"] == 5.0 and plant["operating_point"]["y_name"] == "y"


BAD = {
    "a missing column": ({"header": "time,u,level"}, "no column 'y'"),
    "too few samples": ({"samples": MIN_SAMPLES - 1}, f"at least {MIN_SAMPLES}"),
    "an input that never moves": ({"u": "constant"}, "never moves"),
    "a NaN": ({"y_value": "nan"}, "non-finite"),
    "an inf": ({"u_value": "inf"}, "non-finite"),
    "a time column that is not uniform": ({"time": "jitter"}, "not uniform"),
    "a time column that goes back": ({"time": "back"}, "does not increase"),
    "an input outside the limits": ({"limits": ("u_min=0", "u_max=10")}, "outside the limits"),
    "a process that never settles": ({"y": "ramp"}, "never settles"),
    "a gain hidden in the noise": ({"y": "noise"}, "not significant"),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_bad_data_is_refused_in_one_line_before_anything_is_written(
    case, tmp_path, monkeypatch, capsys
) -> None:
    change, expected = BAD[case]
    samples = change.get("samples", 600)
    u = steps(samples)
    if change.get("u") == "constant":
        u = np.full(samples, 5.0)
    y = 0.35 * simulate(true_plant("fopdt_fractional"), u - 5.0) / 0.35
    rng = np.random.default_rng(0)
    if change.get("y") == "ramp":  # an integrator: the output drifts with the input
        y = 0.01 * np.cumsum(u - 5.0)
    if change.get("y") == "noise":
        y = 0.001 * simulate(true_plant("fopdt_fractional"), u - 5.0) + rng.normal(0, 1, samples)
    time = np.arange(samples, dtype=float)
    if change.get("time") == "jitter":
        time[samples // 2 :] += 0.3
    if change.get("time") == "back":
        time[10] = time[8]
    data = _record(tmp_path, u=u, y=y, time=time)
    text = data.read_text().splitlines()
    if "header" in change:
        text[0] = change["header"]
    if "y_value" in change:
        text[30] = text[30].rsplit(",", 1)[0] + ",nan"
    if "u_value" in change:
        first, _, rest = text[40].split(",")
        text[40] = f"{first},inf,{rest}"
    data.write_text("\n".join(text) + "\n")
    limits = change.get("limits", ("u_min=-10", "u_max=30"))
    code, output, out = _identify(tmp_path, monkeypatch, capsys, f"data={data}", *limits)
    assert code == 2
    assert output.count("\n") == 1 and output.startswith("procrl.identify: "), output
    assert expected in output
    assert not out.exists()


def test_missing_arguments_and_a_typo_are_refused_in_one_line(
    tmp_path, monkeypatch, capsys
) -> None:
    data = _record(tmp_path)
    code, output, _ = _identify(tmp_path, monkeypatch, capsys, f"data={data}")
    assert code == 2 and "u_min= is required" in output and output.count("\n") == 1
    code, output, _ = _identify(tmp_path, monkeypatch, capsys, f"data={data}", "u_mn=0")
    assert code == 2 and "did you mean 'u_min'" in output


@pytest.mark.slow
def test_the_printed_command_trains_from_another_directory(tmp_path, monkeypatch, capsys) -> None:
    """procrl.identify in process, then its printed line as the shell runs it (a process,
    debug=smoke) from a folder that is neither the repository nor the record's."""
    u, y = step_test(true_plant("second_order_zero"), noise=0.01, seed=0)
    data = write_csv(tmp_path / "step.csv", u, y)
    code, output, out = _identify(
        tmp_path, monkeypatch, capsys, f"data={data}", "u_min=-10", "u_max=30"
    )
    assert code == 0, output
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    words = shlex.split(output.strip().splitlines()[-1])
    run_dir = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, *words[1:], "debug=smoke", f"hydra.run.dir={run_dir}"],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    written = yaml.safe_load((out / "plant" / "identified.yaml").read_text())
    assert config["plant"]["num"] == written["num"]
    assert config["plant"]["randomize"] == written["randomize"]  # the identified ranges
    assert config["structure"]["training_mismatch_filter"] == 0.0  # trained unfiltered
    from procrl import Controller

    assert Controller.load(run_dir).model.mismatch_filter == 1.0  # as shipped


def test_a_record_without_a_time_column_takes_its_period_from_dt(tmp_path) -> None:
    from procrl.identification.record import DataError, read_csv

    u = steps(120)
    lines = ["u,y", *(f"{v:g},{0.1 * v:g}" for v in u)]
    path = tmp_path / "no_time.csv"
    path.write_text("\n".join(lines) + "\n")
    record = read_csv(path, dt=0.5)
    assert record.dt == 0.5 and record.samples == 120 and record.u0 == 5.0
    with pytest.raises(DataError, match="dt=<period>"):
        read_csv(path)  # neither a time column nor dt
    timed = _record(tmp_path, u=u, y=0.1 * u)
    assert read_csv(timed).dt == 1.0
    with pytest.raises(DataError, match="disagrees with the time column"):
        read_csv(timed, dt=2.0)


def test_identify_imports_no_torch() -> None:
    """The command starts in seconds: the record, the fit, the plant file and SIMC need
    no torch (a family's ranges are checked without drawing one)."""
    code = "import sys, procrl.identify; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"


@pytest.mark.parametrize(
    ("sigma", "floor", "delay"),
    [
        (0.05, 0.0, [0, 0]),  # 4σ = 0.2 sample: the neighbours are told apart
        (0.3, 0.0, [-1, 1]),  # 4σ = 1.2: the fit cannot tell θ ± 1 from θ
        (66.0, 0.0, [-1, 1]),  # barely determined: at most the robustness grid's ±1
        (float("nan"), 0.0, [-1, 1]),  # no standard error at all: the widest
        (0.05, 1.0, [-1, 1]),  # uncertainty.dead_time=1 keeps them whatever the fit
    ],
)
def test_the_dead_time_family_is_sized_by_the_record(sigma, floor, delay) -> None:
    from types import SimpleNamespace

    from procrl.identification.plant_file import Uncertainty

    model = SimpleNamespace(gain=2.0, time_constants=(10.0,), dt=1.0, delay_samples=4)
    fit = SimpleNamespace(model=model, std={"gain": 0.01, "time_constant": 0.1, "dead_time": sigma})
    assert Uncertainty(dead_time=floor).ranges(fit)["delay"] == delay
    model.delay_samples = 0  # no whole sample to remove: a plant ahead of its input
    assert Uncertainty(dead_time=floor).ranges(fit)["delay"] == [0, delay[1]]
