"""procrl.identification.fit on records in segments, with a drift, and reverse acting:
the whiteness check, plain numbers and one-line refusals of numeric failures."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from conftest import run_apart
from procrl.identification import search
from procrl.identification.command import cli
from procrl.identification.example import step_test, true_plant, write_csv
from procrl.identification.fit import identify
from procrl.identification.models import LagModel
from procrl.identification.record import DataError, Record
from procrl.identification.residuals import autocorrelation, whiteness

TRUE = {"gain": 0.35, "time_constant": 7.0, "dead_time": 2.5}  # fopdt_fractional


def fopdt_record(samples=1500, noise=0.02, seed=4):
    return step_test(true_plant("fopdt_fractional"), samples=samples, noise=noise, seed=seed)


def within_errors(fit, sigmas=4.0) -> None:
    for name, true in TRUE.items():
        value = fit.as_dict()["parameters"][name]
        assert abs(value - true) < sigmas * fit.std[name], (name, value, fit.std[name])


def test_a_record_in_segments_is_fitted_across_its_gaps() -> None:
    """Two stretches cut out mid-transient: each later segment restarts at its fitted
    level, so the model is the process's; joined as one, the jumps bias it."""
    u, y = fopdt_record()
    kept = np.ones(u.size, bool)
    kept[420:470] = kept[905:930] = False
    record = Record(u=u[kept], y=y[kept], dt=1.0, segments=((0, 420), (420, 855), (855, 1425)))
    fit = identify(record, drift=False)
    within_errors(fit)
    assert fit.segments == 3 and fit.whiteness["white"] and fit.fit_validation > 90
    joined = identify(Record(u=u[kept], y=y[kept], dt=1.0), drift=False)
    assert joined.fit_estimation < fit.fit_estimation - 2
    assert not joined.whiteness["white"]


def test_one_segment_is_the_fit_of_the_record_without_segments() -> None:
    u, y = fopdt_record(samples=600)
    plain = identify(Record(u=u, y=y, dt=1.0), kind="auto")
    one = identify(Record(u=u, y=y, dt=1.0, segments=((0, 600),)), kind="auto")
    assert one.model == plain.model and one.std == plain.std and one.aic == plain.aic
    np.testing.assert_array_equal(one.simulated, plain.simulated)


def test_a_segment_shorter_than_the_dead_time_is_fitted() -> None:
    u, _ = step_test(true_plant("fopdt_fractional"), samples=600, seed=3)
    model = LagModel(gain=0.35, time_constants=(7.0,), dead_time=6.5, dt=1.0)
    y = 2.0 + model.simulate(u - u[0])
    fit = identify(Record(u=u, y=y, dt=1.0, segments=((0, 300), (300, 304), (304, 600))))
    assert fit.model.dead_time == pytest.approx(6.5, abs=0.01)
    assert model.simulate(np.ones(4)).tolist() == [0.0] * 4  # the input never arrives


def test_segments_that_do_not_cover_the_record_are_refused_in_one_line() -> None:
    u, y = fopdt_record(samples=600)
    with pytest.raises(DataError, match="do not cover"):
        identify(Record(u=u, y=y, dt=1.0, segments=((0, 300), (310, 600))))


@pytest.mark.parametrize("drift", [True, "auto"])
def test_a_known_drift_is_recovered_with_the_gain(drift) -> None:
    """0.002 per sample on a known FOPDT sampled every 2 time units: 0.001 per time unit."""
    u, y = fopdt_record()
    y = y + 0.002 * np.arange(y.size)
    fit = identify(Record(u=u, y=y, dt=2.0), drift=drift)
    trend = fit.as_dict()["drift"]
    assert trend["kept"] and trend["mode"] == str(drift).lower()
    assert abs(trend["slope"] - 0.001) < 3 * trend["std"]
    assert abs(fit.model.gain - 0.35) < 4 * fit.std["gain"]
    assert fit.whiteness["white"]
    ignored = identify(Record(u=u, y=y, dt=2.0), drift=False)
    assert abs(ignored.model.gain - 0.35) > 10 * ignored.std["gain"]  # the drift biases it
    none = {"mode": "false", "kept": False, "slope": None, "std": None}
    assert ignored.as_dict()["drift"] == none


def test_drift_auto_on_a_record_without_one_is_the_plain_fit() -> None:
    u, y = fopdt_record(samples=800, seed=2)
    plain = identify(Record(u=u, y=y, dt=1.0), drift=False)
    auto = identify(Record(u=u, y=y, dt=1.0), drift="auto")
    assert auto.model == plain.model and auto.std == plain.std
    assert not auto.drift.kept and abs(auto.drift.slope) < 3 * auto.drift.std


def test_drift_must_be_true_false_or_auto() -> None:
    u, y = fopdt_record(samples=200)
    with pytest.raises(DataError, match="drift must be true, false or auto"):
        identify(Record(u=u, y=y, dt=1.0), drift="sometimes")


def test_the_residuals_of_the_right_model_are_white() -> None:
    u, y = fopdt_record(samples=1000, seed=0)
    check = identify(Record(u=u, y=y, dt=1.0), drift=False).as_dict()["whiteness"]
    assert check["white"] and check["warning"] is None and check["lags"] == 20
    assert check["band"] == pytest.approx(2.58 / math.sqrt(700))
    assert isinstance(check["worst_lag"], int) and 1 <= check["worst_lag"] <= 20


def test_unmodelled_dynamics_and_a_drift_are_warned_of() -> None:
    u, y = step_test(true_plant("second_order_zero"), noise=0.001, seed=1)
    check = identify(Record(u=u, y=y, dt=1.0), drift=False).as_dict()["whiteness"]
    assert not check["white"] and check["outside"] > 0
    assert "model=sopdt" in check["warning"] and "unmodelled dynamics" in check["warning"]
    u, y = fopdt_record()
    drifting = Record(u=u, y=y + 0.002 * np.arange(y.size), dt=1.0)
    check = identify(drifting, drift=False).as_dict()["whiteness"]
    assert not check["white"] and "likely a slow drift" in check["warning"]
    assert "drift=true" in check["warning"] and "a longer record" in check["warning"]


def test_the_autocorrelation_reaches_across_no_gap() -> None:
    residuals = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
    r, pairs = autocorrelation(residuals, [(0, 3), (3, 6)], 2)
    # within (1, -1, 1) and (-1, 1, -1): two products each at lag 1, one at lag 2
    np.testing.assert_allclose(r, [1.0, -4 / 6, 2 / 6])
    np.testing.assert_array_equal(pairs, [6, 4, 2])
    assert whiteness(np.random.default_rng(0).normal(size=2000), [(0, 2000)])["white"]


@pytest.mark.parametrize("kind", ["fopdt", "sopdt", "auto"])
def test_a_reverse_acting_process_identifies_as_its_mirror(kind) -> None:
    u, y = fopdt_record(samples=800, seed=5)
    direct = identify(Record(u=u, y=4.0 + y, dt=1.0), kind=kind, drift=False)
    reverse = identify(Record(u=u, y=4.0 - y, dt=1.0), kind=kind, drift=False)
    assert reverse.model.gain == pytest.approx(-direct.model.gain, rel=1e-5)
    assert reverse.model.time_constants == pytest.approx(direct.model.time_constants, rel=1e-4)
    assert reverse.model.dead_time == pytest.approx(direct.model.dead_time, rel=1e-4)
    assert reverse.std["gain"] == pytest.approx(direct.std["gain"], rel=1e-3)


@pytest.mark.parametrize("kind", ["fopdt", "sopdt", "auto"])
@pytest.mark.parametrize("drift", [False, True])
def test_the_report_holds_python_numbers_only(kind, drift) -> None:
    u, y = fopdt_record(samples=400, seed=1)
    report = identify(Record(u=u, y=y, dt=1.0), kind=kind, drift=drift).as_dict()
    yaml.safe_dump(report)  # numpy's scalars would raise a RepresenterError
    json.dumps(report, allow_nan=False)

    def numbers(value):
        if isinstance(value, dict):
            return [n for item in value.values() for n in numbers(item)]
        return [value] if not isinstance(value, str | type(None)) else []

    assert all(type(n) in (float, int, bool) for n in numbers(report))


@pytest.mark.parametrize(
    "failure", [ValueError("x0 is infeasible"), np.linalg.LinAlgError("SVD did not converge")]
)
def test_a_numeric_failure_inside_the_fit_is_one_line(failure, monkeypatch) -> None:
    u, y = fopdt_record(samples=300)

    def fails(*args, **kwargs):
        raise failure

    monkeypatch.setattr(search.np.linalg, "lstsq", fails)
    with pytest.raises(DataError) as refused:
        identify(Record(u=u, y=y, dt=1.0))
    assert "\n" not in str(refused.value) and "failed numerically" in str(refused.value)


def test_a_model_whose_output_is_not_finite_is_refused_in_one_line(monkeypatch) -> None:
    u, y = fopdt_record(samples=300)
    monkeypatch.setattr(LagModel, "simulate", lambda self, u: np.full(u.size, np.nan))
    with pytest.raises(DataError, match="no fopdt model fits") as refused:
        identify(Record(u=u, y=y, dt=1.0))
    assert "\n" not in str(refused.value)


@pytest.mark.parametrize("fast", [3.0, 7.999, 8.0, 0.001])
def test_two_lags_sample_as_their_step_response_equal_close_or_far(fast) -> None:
    """The closed form keeps its digits where the partial fractions cancel (close lags)
    and where they do not exist (equal lags)."""
    model = LagModel(gain=-1.5, time_constants=(8.0, fast), dead_time=2.3, dt=0.25)
    t = np.maximum(0.25 * np.arange(400) - 2.3, 0.0)
    if fast == 8.0:
        shape = 1 - np.exp(-t / 8.0) * (1 + t / 8.0)
    else:
        shape = 1 - (8.0 * np.exp(-t / 8.0) - fast * np.exp(-t / fast)) / (8.0 - fast)
    expected = -1.5 * shape
    tolerance = 1e-9 if fast == 7.999 else 1e-12  # the reference's own cancellation
    np.testing.assert_allclose(model.simulate(np.ones(400)), expected, atol=tolerance)


def test_a_long_record_announces_its_search() -> None:
    u, y = fopdt_record(samples=12_000)
    lines = []
    identify(Record(u=u, y=y, dt=1.0), drift=False, progress=lines.append)
    assert len(lines) == 1 and lines[0].startswith("12,000 samples, about 14 candidate fits")
    identify(Record(u=u[:5000], y=y[:5000], dt=1.0), drift=False, progress=lines.append)
    assert len(lines) == 1


def _cli(argv, monkeypatch, capsys) -> tuple[int, str, str]:
    """procrl.identify in process, as the shell starts it: exit status, stdout, stderr."""
    return run_apart(cli, argv, monkeypatch, capsys)


def test_identify_prints_the_drift_and_one_warning_line(tmp_path, monkeypatch, capsys) -> None:
    u, y = fopdt_record()
    data = write_csv(tmp_path / "drift.csv", u, 2.0 + y + 0.002 * np.arange(y.size))
    argv = [f"data={data}", "u_min=-10", "u_max=30", f"out={tmp_path / 'out'}"]
    code, _, err = _cli([*argv, "drift=false"], monkeypatch, capsys)
    assert code == 0 and err.count("\n") == 1
    assert err.startswith("procrl.identify: warning: the residuals are not white")
    code, out, err = _cli(argv, monkeypatch, capsys)  # drift: auto
    assert code == 0 and err == "" and "drift 0.00199 ± " in out and "(kept)" in out
    report = json.loads((tmp_path / "out" / "identification.json").read_text())
    assert report["drift"]["kept"] and report["whiteness"]["white"]
