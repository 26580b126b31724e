"""procrl.robustness_report: the table over seeds and groups, the runs left out, the figure."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import pytest

import procrl
from conftest import copy_of
from procrl.baselines.reference import OPTIMUM, PI, RL
from procrl.files import EVALUATION_DIR
from procrl.reports.comparison import gap_percent
from procrl.reports.robustness import RobustnessGrid, cell_name
from procrl.reports.robustness_report import EVALUATE_COMMAND, main
from procrl.reports.robustness_runs import latest_evaluation

GRID = RobustnessGrid(gains=[1.25], time_constants=[1.0], delays=[0], input_step=0.0)
DRIFT = cell_name(1.25, 1.0, 0)
STEP = GRID.steps()[0].name  # "output step +0.5"
T_975_1 = 12.706204736  # Student t, 97.5 % quantile, one degree of freedom


def controllers(procrl_return: float, pi: float, optimum: float, ss_err: float) -> dict:
    figures = {"iae": 1.0, "tv": 1.0}
    return {
        RL: {"return": procrl_return, "ss_err": ss_err, **figures},
        PI: {"return": pi, "ss_err": 0.0, **figures},
        OPTIMUM: {"return": optimum, "ss_err": 0.0, **figures},
    }


def robustness_json(
    drift: tuple[float, float], step: tuple[float, float], *, pi=(-11.0, -25.0), optimum=(-8, -18)
) -> dict:
    """A 2-cell grid as procrl.evaluate writes it: (procrl return, ss err) per row."""
    rows = []
    for (name, where), (value, ss_err), pi_return, best in zip(
        ((DRIFT, {"gain": 1.25, "time_constant": 1.0, "delay": 0}), (STEP, {})),
        (drift, step),
        pi,
        optimum,
        strict=True,
    ):
        rows.append(
            {
                "cell": name,
                **where,
                "plant": {"num": [0.0625], "den": [1.0, -0.86, 0.0, 0.0]},
                "controllers": controllers(value, pi_return, best, ss_err),
                "gap_to_pi_pct": gap_percent(value, pi_return),
                "gap_to_optimum_pct": gap_percent(value, best),
            }
        )
    return {"grid": asdict(GRID), "cells": rows, "skipped": [], "run": "<run>"}


def fake_run(directory: Path, seed: int, *overrides: str, evaluations: dict | None = None) -> Path:
    """The files procrl.reports.report.find_runs reads, and robustness.json per
    evaluation folder."""
    (directory / ".hydra").mkdir(parents=True)
    (directory / "config.yaml").write_text(f"seed: {seed}\n")
    listed = "".join(f"- {o}\n" for o in (f"seed={seed}", *overrides))
    (directory / ".hydra" / "overrides.yaml").write_text(listed)
    provenance = {"version": procrl.__version__, "commit": "commit abc1234"}
    (directory / "metrics.json").write_text(json.dumps({"procrl": provenance}))
    for folder, result in (evaluations or {}).items():
        (directory / "evaluation" / folder).mkdir(parents=True)
        (directory / "evaluation" / folder / "robustness.json").write_text(json.dumps(result))
    return directory


@pytest.fixture
def sweeps(tmp_path) -> tuple[Path, Path]:
    """Two sweeps of two evaluated seeds each; sweep A also holds a seed not evaluated."""
    a, b = tmp_path / "sweep_a", tmp_path / "sweep_b"
    fake_run(
        a / "0",
        0,
        evaluations={
            "robustness-20261201-120000": robustness_json((-50.0, 0.5), (-60.0, 0.5)),
            "robustness-20261202-120000-2": robustness_json((-40.0, 0.5), (-60.0, 0.5)),
            # the counter of a second evaluation in the same second: 10 is later than 2
            "robustness-20261202-120000-10": robustness_json((-10.0, 0.001), (-20.0, 0.010)),
        },
    )
    fake_run(
        a / "1",
        1,
        evaluations={
            "robustness-20261202-120000": robustness_json(
                (-12.0, 0.004), (-22.0, 0.030), pi=(-11.0 + 1e-8, -25.0)
            )
        },
    )
    fake_run(a / "2", 2)  # trained, never evaluated
    fake_run(
        b / "0", 0, evaluations={"robustness-20261203-080000": robustness_json((-9, 0), (-24, 0))}
    )
    fake_run(
        b / "1",
        1,
        evaluations={
            "robustness-20261203-080000": robustness_json(
                (-9.5, 0.002), (-23.0, 0.001), optimum=(-8, -18.5)
            )
        },
    )
    return a, b


def table(text: str) -> list[list[str]]:
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    return [[c.strip() for c in row.strip("|").split("|")] for row in rows]


def test_the_latest_evaluation_is_chosen_by_time_stamp_then_counter(sweeps):
    a, _ = sweeps
    assert latest_evaluation(a / "0").parent.name == "robustness-20261202-120000-10"
    assert latest_evaluation(a / "2") is None


def test_the_table_gives_mean_and_interval_over_seeds_per_group(sweeps, tmp_path, capsys):
    a, b = sweeps
    out = tmp_path / "report"
    main([str(a), str(b), "--out", str(out), "--no-figure"])
    text = (out / "robustness.md").read_text()
    assert text == capsys.readouterr().out.split("written: ")[0].removesuffix("\n")
    first = text.splitlines()[0]
    assert first.startswith(f"Generated by `python -m procrl.robustness_report {a} {b} --out")
    assert f"report by procrl {procrl.__version__}; machine: " in first
    assert f"trained by procrl {procrl.__version__};" in first and "abc1234" not in first
    header, drift, step = table(text)
    assert header == [
        "cell (gain, τ, dead time)",
        "PI",
        "optimum",
        "return A",
        "ss max A",
        "vs PI A [%]",
        "return B",
        "ss max B",
        "vs PI B [%]",
    ]
    # A: returns -10 and -12 -> -11.00 ± t(0.975, 1) · stdev / √2 = 12.706 · √2 / √2
    assert drift[:4] == ["×1.25, ×1, +0", "-11.00", "-8.00", f"-11.00 ± {T_975_1:.2f}"]
    assert drift[3] == "-11.00 ± 12.71"
    assert drift[4] == "0.004"  # the worst seed's steady-state error
    # vs PI: -9.09 % and +9.09 % -> 0.0 ± 12.706 · stdev
    gap_half = T_975_1 * (2 * 100 / 11) / 2**0.5 / 2**0.5
    assert drift[5] == f"+0.0 ± {gap_half:.1f}"
    assert drift[6:8] == ["-9.25 ± 3.18", "0.002"]  # 12.706 · 0.3536 / 1.4142
    # the optimum of the step row differs between B's seeds (-18, -18.5): said, not hidden
    assert step[:3] == ["output step +0.5", "-25.00", "-18.12 †"]
    assert step[3:5] == [f"-21.00 ± {T_975_1 * 2**0.5 / 2**0.5:.2f}", "0.030"]
    assert "† the optimum return differs across runs" in text
    assert "output step +0.5: -18.5000 to -18.0000" in text
    assert "the PI return differs" not in text  # 1e-8 apart: the same PI
    # A beats the PI in every seed only under the step (-10 > -11 but -12 < -11)
    assert (
        "- A = sweep_a: 2 seeds (0, 1); beats the PI in every seed in 1 of 2 cells; "
        "worst ss err 0.030 (output step +0.5, seed 1)." in text
    )
    assert "- B = sweep_b: 2 seeds (0, 1); beats the PI in every seed in 2 of 2 cells;" in text
    assert f"- {a / '2'} (seed 2, sweep_a): no robustness evaluation" in text
    assert EVALUATE_COMMAND in text


def test_the_json_holds_the_same_figures(sweeps, tmp_path):
    a, b = sweeps
    main([str(a), str(b), "--no-figure"])  # written in the first root
    summary = json.loads((a / "robustness.json").read_text())
    assert [g["label"] for g in summary["groups"]] == ["sweep_a", "sweep_b"]
    drift = summary["cells"][0]
    assert drift["cell"] == DRIFT and drift["gain"] == 1.25
    figures = drift["groups"]["A"]
    assert figures["return"] == pytest.approx(-11.0)
    assert figures["return_ci95"] == pytest.approx(T_975_1, rel=1e-6)
    assert figures["ss_err_max"] == 0.004 and figures["ss_err_max_seed"] == 1
    assert figures["beats_pi_every_seed"] is False
    assert summary["cells"][1]["optimum_return"] == {
        "mean": -18.125,
        "min": -18.5,
        "max": -18.0,
        "differs": True,
    }
    assert summary["groups"][0]["beats_pi_every_seed"] == 1
    assert summary["groups"][0]["evaluations"][0].endswith(
        "robustness-20261202-120000-10/robustness.json"
    )
    assert summary["no_evaluation"] == [{"run": str(a / "2"), "seed": 2, "group": "sweep_a"}]


def test_a_root_of_several_groups_labels_them_by_their_overrides(tmp_path):
    root = tmp_path / "claims"
    for k, variant in enumerate(("baseline", "no_penalty")):
        result = {"robustness-20261201-000000": robustness_json((-10.0 - k, 0), (-20.0, 0))}
        fake_run(root / str(k), 0, f"variant={variant}", evaluations=result)
    main([str(root), "--no-figure"])
    text = (root / "robustness.md").read_text()
    assert "- A = claims variant=baseline: 1 seed (0);" in text
    assert "- B = claims variant=no_penalty: 1 seed (0);" in text
    assert table(text)[1][3] == "-10.00"  # one seed: no interval


def test_no_evaluated_run_at_all_is_an_error_naming_the_command(tmp_path, capsys):
    fake_run(tmp_path / "sweep" / "0", 0)
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "sweep")])
    assert exit_info.value.code == 2
    message = capsys.readouterr().err
    assert message.startswith("procrl.robustness_report: no run under")
    assert "python -m procrl.evaluate run=<run dir> protocol=robustness" in message
    assert len(message.strip().splitlines()) == 1


def test_a_root_that_is_not_a_directory_is_an_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "absent")])
    assert exit_info.value.code == 2
    assert "is not a directory" in capsys.readouterr().err


@pytest.mark.slow
def test_the_tracking_figure_draws_a_trained_controller(paper_run, tmp_path):
    """The session's smoke run of the paper plant, evaluated on a small grid in this
    process (procrl.evaluate protocol=robustness as a command: test_evaluate)."""
    from hydra import compose, initialize_config_dir

    from procrl.files import CONF_DIR
    from procrl.reports.evaluate import evaluate

    run = copy_of(paper_run, tmp_path)
    overrides = [
        f"run={run}",
        "protocol=robustness",
        "protocol.gains=[1.0,1.25]",
        "protocol.time_constants=[1.0]",
        "protocol.delays=[0]",
        "baselines.optimum=false",
    ]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=overrides)
    evaluate(cfg, run / EVALUATION_DIR / "robustness-20261223-120000", overrides)
    main([str(run), "--out", str(tmp_path / "report")])
    assert (tmp_path / "report" / "robustness_tracking.png").stat().st_size > 10_000
    rows = table((tmp_path / "report" / "robustness.md").read_text())
    assert [r[0] for r in rows[1:]] == [
        "×1, ×1, +0",
        "×1.25, ×1, +0",
        "output step +0.5",
        "input step +1.4",
    ]
    assert all(r[2] == "–" for r in rows[1:])  # baselines.optimum=false: no optimum


def test_the_axes_table_keeps_the_cells_that_change_one_factor_and_the_steps(sweeps, tmp_path):
    from procrl.reports.robustness_report import on_an_axis

    assert on_an_axis({"gain": 1.25, "time_constant": 1.0, "delay": 0})
    assert on_an_axis({"gain": 1.0, "time_constant": 1.0, "delay": -1})
    assert not on_an_axis({"gain": 1.25, "time_constant": 1.3, "delay": 0})
    assert not on_an_axis({"gain": 0.75, "time_constant": 1.0, "delay": 1})
    assert on_an_axis({"cell": "output step +0.5"})
    a, b = sweeps
    out = tmp_path / "report"
    main([str(a), str(b), "--out", str(out), "--no-figure"])
    # every cell of the fixture's grid is on an axis: both tables hold the same rows
    assert table((out / "robustness_axes.md").read_text()) == table(
        (out / "robustness.md").read_text()
    )
