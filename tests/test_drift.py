"""The drift monitor: quiet on the nominal loop whatever its disturbances, flagged within
two set-point responses on a drifted plant, alike in the torch and the ONNX controller."""

from __future__ import annotations

import numpy as np
import pytest

from procrl.deploy.simulation import operator_setpoints
from procrl.rl.controller import Controller
from procrl_runtime import (
    ONNX_FILE,
    DriftMonitor,
    InternalModel,
    OnnxController,
    monitor_for,
    settling_samples,
)

GAIN, POLE, DELAY = 0.05 / 0.14, 0.86, 2  # the paper plant 0.05 z^-3 / (1 - 0.86 z^-1)
NOISE = 0.05  # 1 % of the set-points' span


def setpoints(samples: int, seed: int) -> np.ndarray:
    """At rest for 50 samples, then integer set-points in 0 … 5 held 100–250 samples."""
    return operator_setpoints(samples, 0, 5, np.random.default_rng(seed))


def pi_loop(
    sp: np.ndarray,
    *,
    gain: float = 1.0,
    lag: float = 1.0,
    delay: int = 0,
    seed: int = 0,
    load: tuple[int, float] | None = None,
    output_step: tuple[int, float] | None = None,
    repaired: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(y, ŷ)``: a PI on the paper plant drifted to ``gain``, time constant × ``lag``
    and ``delay`` samples more dead time (the nominal plant again from sample
    ``repaired`` on), its nominal model run beside it."""
    rng = np.random.default_rng(seed)
    pole = POLE ** (1.0 / lag)
    b, n = GAIN * gain * (1 - pole), DELAY + delay
    b_model = GAIN * (1 - POLE)
    x = x_model = integral = 0.0
    u = np.zeros(sp.size)
    y, y_model = np.zeros(sp.size), np.zeros(sp.size)
    for t in range(sp.size):
        if t == repaired:
            pole, b, n = POLE, b_model, DELAY
        applied = u[t - 1 - n] if t - 1 - n >= 0 else 0.0
        if load and t >= load[0]:
            applied += load[1]
        x = pole * x + b * applied
        y[t] = x + (output_step[1] if output_step and t >= output_step[0] else 0.0)
        y[t] += rng.normal(0.0, NOISE)
        x_model = POLE * x_model + b_model * (u[t - 1 - DELAY] if t - 1 - DELAY >= 0 else 0.0)
        y_model[t] = x_model
        error = sp[t] - y[t]
        integral += 0.3 * error
        u[t] = np.clip(2.0 * error + integral, -10.0, 30.0)
    return y, y_model


def flags(sp, y, y_model, noise_std=NOISE) -> np.ndarray:
    monitor = DriftMonitor(settle=3 + 20, noise_std=noise_std)
    return np.array(
        [monitor.update(y=y[t], y_model=y_model[t], setpoint=sp[t]) for t in range(sp.size)]
    )


def test_the_nominal_loop_is_never_flagged_under_noise_a_load_and_an_output_step() -> None:
    sp = setpoints(20_000, seed=0)
    changes = np.flatnonzero(np.diff(sp)) + 1
    for load, step in [((7_000, 1.4), (13_000, 1.0)), ((changes[5] + 3, 1.4), (changes[9], 1.0))]:
        y, y_model = pi_loop(sp, load=load, output_step=step, seed=1)
        # the loop's own noise estimate alone, and the file's noise level
        assert not flags(sp, y, y_model, noise_std=0.0).any()
        assert not flags(sp, y, y_model).any()


CORNERS = [(g, lag, d) for g in (0.75, 1.25) for lag in (0.7, 1.3) for d in (-1, 1)]


@pytest.mark.parametrize(("gain", "lag", "delay"), [*CORNERS, (0.8, 1.0, 0), (1.25, 1.0, 0)])
def test_a_drifted_plant_is_flagged_after_its_second_setpoint_response(gain, lag, delay) -> None:
    sp = setpoints(1_500, seed=2)
    second = (np.flatnonzero(np.diff(sp)) + 1)[1]
    y, y_model = pi_loop(sp, gain=gain, lag=lag, delay=delay, seed=3)
    flagged = flags(sp, y, y_model)
    assert flagged.any()
    first = int(np.argmax(flagged))
    assert second < first <= second + 100  # once the second response has come to rest
    assert first <= 500


def test_the_estimate_is_the_plants_gain_against_the_models_and_clears_when_it_matches():
    sp = setpoints(3_000, seed=4)
    half = 1_500
    y, y_model = pi_loop(sp, gain=0.8, seed=5, repaired=half)
    monitor = DriftMonitor(settle=23, noise_std=NOISE)
    states = []
    for t in range(sp.size):
        states.append(monitor.update(y=y[t], y_model=y_model[t], setpoint=sp[t]))
        if t == half - 1:
            assert monitor.drifted[0]
            assert monitor.estimate[0] == pytest.approx(0.8 - 1.0, abs=0.03)
            assert monitor.statistic[0] > 23.93
    after = np.flatnonzero(np.diff(sp[half:])) + half + 1
    assert not states[-1]
    assert not any(states[after[1] + 60 :])  # matched again from its second response on


def test_no_setpoint_change_no_experiment() -> None:
    monitor = DriftMonitor(settle=23)
    rng = np.random.default_rng(0)
    for _ in range(2_000):  # a plant whose gain is far off, never excited
        monitor.update(y=0.5 * 2.0 + rng.normal(0, NOISE), y_model=2.0, setpoint=1.0)
    assert not monitor.drifted.any() and monitor.statistic[0] == 0.0


def test_the_settling_time_is_read_from_the_model() -> None:
    model = InternalModel(
        a=[[POLE]], b=[[1.0]], c=[[0.0]], d=[[0.0]], u_min=-10, u_max=30, trim_gain=0.05,
        trim_band=0.02, direction=1.0,
    )  # fmt: skip
    assert settling_samples(model) == model.horizon + 1 + 20  # 3 τ = 19.9 samples
    assert monitor_for(None) is None


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"settle": 0}, "settle"),
        ({"settle": 5, "window": 1}, "window"),
        ({"settle": 5, "gain_tolerance": 0.0}, "gain_tolerance"),
        ({"settle": 5, "noise_std": -1.0}, "noise_std"),
    ],
)
def test_bad_settings_are_refused_by_name(options, message) -> None:
    with pytest.raises(ValueError, match=message):
        DriftMonitor(**options)


def test_the_torch_and_the_onnx_controller_monitor_alike(paper_run) -> None:
    """The same drifted loop's record (gain × 0.75) through both: one flag, one sample."""
    torch_controller = Controller.load(paper_run)
    onnx_controller = OnnxController.load(paper_run / ONNX_FILE)
    assert torch_controller.drift is not None and onnx_controller.drift is not None
    sp = setpoints(1_200, seed=6)
    b = 0.75 * GAIN * (1 - POLE)
    x, u_past, y_record = 0.0, [0.0] * (DELAY + 1), []
    rng = np.random.default_rng(7)
    for t in range(sp.size):
        x = POLE * x + b * u_past[-(DELAY + 1)]
        y = x + rng.normal(0.0, NOISE)
        y_record.append(y)
        u_past.append(torch_controller.step(y=y, setpoint=sp[t]))
    torch_controller.reset()
    seen = {"torch": [], "onnx": []}
    for t in range(sp.size):
        torch_controller.step(y=y_record[t], setpoint=sp[t])
        onnx_controller.step(y=y_record[t], setpoint=sp[t])
        seen["torch"].append(torch_controller.drift.statistic[0])
        seen["onnx"].append(onnx_controller.drift.statistic[0])
        if t == sp.size - 1:
            assert torch_controller.drift.drifted[0] and onnx_controller.drift.drifted[0]
            assert torch_controller.drift.estimate[0] == pytest.approx(-0.25, abs=0.05)
    np.testing.assert_allclose(seen["onnx"], seen["torch"], rtol=1e-3, atol=1e-6)


def test_each_output_of_several_is_judged_on_its_own() -> None:
    """Two outputs, one set-point schedule: output 0's plant 30 % above its model, output
    1's as modelled."""
    sp = setpoints(1_500, seed=8)
    y0, model0 = pi_loop(sp, gain=1.3, seed=9)
    y1, model1 = pi_loop(sp, seed=10)
    monitor = DriftMonitor(n_y=2, settle=23, noise_std=[NOISE, NOISE])
    for t in range(sp.size):
        monitor.update(y=[y0[t], y1[t]], y_model=[model0[t], model1[t]], setpoint=[sp[t], sp[t]])
    assert monitor.drifted.tolist() == [True, False]
    assert monitor.estimate[0] == pytest.approx(0.3, abs=0.05)
