"""The robustness protocol: drifted plants and unmeasured steps, against the nominal PI
and the optimum recomputed per cell."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from conftest import PAPER
from procrl.baselines.optimum import OptimalController
from procrl.baselines.pi import PIController
from procrl.baselines.reference import OPTIMUM, PI, RL, rollout_controllers
from procrl.plant.env import make_eval_env
from procrl.plant.lti import PlantSpec
from procrl.plant.metrics import episode_metrics, summarize
from procrl.plant.protocol import EVAL_ALPHA, TEST_SETPOINTS
from procrl.reports import grid_progress, robustness
from procrl.reports.robustness import RobustnessGrid, markdown, run_grid
from procrl.reports.robustness_maps import heat_map
from procrl.rl.controller import Controller
from procrl.rl.networks import Dims, NetworkSpec

NOMINAL_PI = PIController(kp=3.515, ki=0.542, u_min=-10.0, u_max=30.0)


def untrained_controller() -> Controller:
    torch.manual_seed(0)
    dims = Dims(window=3, n_features=2, d_a=2, n_u=1, u_min=-10.0, u_max=30.0, y_scale=5.0)
    spec = NetworkSpec(hidden_size=8, actor="velocity")
    return Controller(spec.make_actor(dims), spec, dims)


def pi_return_by_hand(b: float, a: float, kp: float, ki: float, setpoint: float) -> float:
    """The velocity PI on y_{t+1} = a y_t + b u_{t-2}, scored as the public test does."""
    y, u, error_last, total = [0.0], [0.0, 0.0, 0.0], 0.0, 0.0  # u_{-3}, u_{-2}, u_{-1}
    alpha1, alpha2 = EVAL_ALPHA
    for _ in range(200):
        error = setpoint - y[-1]
        move = min(max(u[-1] + kp * (error - error_last) + ki * error, -10.0), 30.0)
        error_last = error
        u.append(move)
        y.append(a * y[-1] + b * u[-3])
        increments = alpha1 * (u[-1] - u[-2]) ** 2 + alpha2 * (u[-2] - u[-3]) ** 2
        total -= abs(setpoint - y[-1]) + math.sqrt(increments)
    return total


@pytest.mark.slow
def test_a_drifted_cell_scores_the_nominal_pi_and_the_optimum_of_that_plant():
    grid = RobustnessGrid(
        gains=[1.25], time_constants=[1.0], delays=[0], output_step=0.0, input_step=0.0
    )
    result = run_grid(untrained_controller(), PlantSpec(**PAPER), grid, pi=NOMINAL_PI)
    (cell,) = result["cells"]
    assert cell["cell"] == "gain ×1.25, time constant ×1, dead time +0"
    expected_pi = np.mean(
        [pi_return_by_hand(0.0625, 0.86, 3.515, 0.542, sp) for sp in TEST_SETPOINTS]
    )
    assert cell["controllers"][PI]["return"] == pytest.approx(expected_pi, abs=2e-3)
    drifted = PlantSpec(num=[0.0625], den=[1, -0.86, 0, 0], dt=1.0, u_min=-10.0, u_max=30.0)
    env = make_eval_env(drifted, TEST_SETPOINTS)
    optima = [OptimalController(drifted) for _ in TEST_SETPOINTS]
    optimum = summarize(episode_metrics(rollout_controllers(env, optima)))
    assert cell["controllers"][OPTIMUM]["return"] == pytest.approx(optimum["return"], abs=1e-4)
    assert cell["controllers"][OPTIMUM]["return"] > -13.73  # more gain, less effort
    # the PI's integral action removes the offset on the drifted plant
    assert cell["controllers"][PI]["ss_err"] < 1e-3


@pytest.mark.slow
def test_the_grid_runs_every_cell_and_the_steps_and_lists_what_cannot_run():
    grid = RobustnessGrid(gains=[0.75, 1.25], time_constants=[1.3], delays=[-3, 1])
    result = run_grid(
        untrained_controller(), PlantSpec(**PAPER), grid, pi=NOMINAL_PI, optimum_horizon=None
    )
    names = [row["cell"] for row in result["cells"]]
    assert names == [
        "gain ×0.75, time constant ×1.3, dead time +1",
        "gain ×1.25, time constant ×1.3, dead time +1",
        "output step +0.5",
        "input step +1.4",
    ]
    assert len(result["skipped"]) == 2 and "cannot remove 3" in result["skipped"][0]
    for row in result["cells"]:
        assert set(row["controllers"]) == {RL, PI}
        assert math.isfinite(row["gap_to_pi_pct"])
    step = result["cells"][2]["controllers"][PI]
    assert step["ss_err"] < 0.01  # the PI rejects the unmeasured output step
    table = markdown(result)
    assert table.count("\n| ") == 4 and "not run: gain ×0.75" in table
    figure = heat_map(result)
    assert len(figure.axes) == 3  # two dead-time panels and the colour bar


def test_off_a_terminal_the_grid_says_its_cells_first_then_a_line_per_tenth(monkeypatch, capsys):
    """A log (CI, a file) gets no bar: the plan with the number of cells, the first cell's
    time with the estimate of the rest, a line per tenth of the cells and the total. Each
    episode takes a second of a clock that only the stand-in for the simulation moves."""
    clock = [0.0]

    def one_second_an_episode(controller, plant, protocol, **references):
        clock[0] += len(protocol.setpoints)
        return {"controllers": {RL: {"mean": dict.fromkeys(robustness.COLUMNS, 0.0)}}}, {}

    monkeypatch.setattr(robustness, "compare", one_second_an_episode)
    monkeypatch.setattr(grid_progress, "time", SimpleNamespace(monotonic=lambda: clock[0]))
    grid = RobustnessGrid(delays=[-3, -1, 0, 1])  # -3: more than the plant's dead time
    run_grid(untrained_controller(), PlantSpec(**PAPER), grid, pi=None, optimum_horizon=30)
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == (
        "robustness: 27 cells of the drift grid (8 episodes each; 9 more cannot be simulated) "
        "and 2 steps (1 episode each), 200 samples an episode, for procrl, the optimum "
        "(horizon 30); an estimate of the time after the first cell"
    )
    # 26 cells of 8 s and 2 steps of 1 s to go
    first = "cell 1/29 (gain ×0.75, time constant ×0.7, dead time -1) in 8 s"
    assert lines[1] == f"robustness: {first}: about 3 min 30 s for the rest"
    assert lines[2] == (
        "robustness: cell 3/29 (gain ×0.75, time constant ×1.3, dead time -1), 24 s in, "
        "ETA 3 min 14 s"
    )
    assert [line.split(" (")[0] for line in lines[3:-1]] == [
        f"robustness: cell {k}/29" for k in range(6, 29, 3)
    ]
    assert lines[-1] == "robustness: 29 cells in 3 min 38 s"


def heat_map_of(gaps: dict[tuple[float, float, int], float | None]) -> dict:
    """A robustness result of just the cells a heat map reads."""
    cells = [
        {"gain": g, "time_constant": f, "delay": d, "gap_to_pi_pct": gap}
        for (g, f, d), gap in gaps.items()
    ]
    grid = {
        "gains": sorted({g for g, _, _ in gaps}),
        "time_constants": sorted({f for _, f, _ in gaps}),
        "delays": sorted({d for _, _, d in gaps}),
    }
    return {"grid": grid, "cells": cells}


def test_the_heat_maps_scale_fits_its_gaps_and_its_labels_never_say_minus_zero():
    gaps = {(0.75, 1.0, 0): -1.96, (1.0, 1.0, 0): -0.04, (1.25, 1.0, 0): 12.3, (1.0, 1.3, 0): None}
    gaps |= {(0.75, 1.3, 0): 2.0, (1.25, 1.3, 0): -7.0}
    figure = heat_map(heat_map_of(gaps))
    ax = figure.axes[0]
    (image,) = ax.get_images()
    assert image.norm.vmin == -15.0 and image.norm.vmax == 15.0  # ±12.3 % up to 5 % steps
    labels = sorted(text.get_text() for text in ax.texts)
    assert labels == sorted(["-2.0", "0", "+12", "n/a", "+2.0", "-7.0"])
    # a small gap is coloured, not white: its colour differs from that of 0
    assert tuple(image.cmap(image.norm(-1.96))) != tuple(image.cmap(image.norm(0.0)))


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"gains": []}, "protocol.gains"),
        ({"time_constants": [0]}, "protocol.time_constants"),
        ({"delays": [0.5]}, "protocol.delays"),
        ({"step_time": 200}, "protocol.step_time"),
    ],
)
def test_a_bad_grid_is_refused(fields, message):
    with pytest.raises(ValueError, match=message):
        RobustnessGrid(**fields)


def test_a_grid_with_nothing_to_run_is_refused():
    grid = RobustnessGrid(delays=[-5], output_step=0.0, input_step=0.0)
    with pytest.raises(ValueError, match="nothing to run"):
        run_grid(untrained_controller(), PlantSpec(**PAPER), grid, pi=None, optimum_horizon=None)
    with pytest.raises(ValueError, match=r"protocol\.delays"):
        RobustnessGrid(delays=[True])
