"""Sweeps through hydra's launchers and the Optuna sweeper, and procrl.report on them."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from procrl.report import interval, main


def sweep(tmp_path: Path, *overrides: str, multirun: bool = True) -> Path:
    directory = tmp_path / "sweep"
    flags = ["-m"] if multirun else []
    command = [sys.executable, "-m", "procrl.train", *flags, "debug=smoke"]
    result = subprocess.run(
        [*command, f"hydra.sweep.dir={directory}", *overrides],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return directory


def test_confidence_interval_is_student_t_over_seeds():
    mean, half = interval([1.0, 2.0, 3.0])
    assert mean == 2.0 and half == pytest.approx(4.302653 * 1.0 / 3**0.5, rel=1e-5)
    assert interval([1.0])[1] != interval([1.0])[1]  # nan: one seed has no interval


@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["basic", "joblib", "submitit_local"])
def test_a_two_job_sweep_runs_and_report_gives_one_row_per_group(tmp_path, launcher, capsys):
    directory = sweep(
        tmp_path, f"hydra/launcher={launcher}", "seed=0", "reward.alpha=[0.01,0.005],[]"
    )
    assert sorted(p.name for p in directory.iterdir() if p.is_dir() and p.name.isdigit()) == [
        "0",
        "1",
    ]
    main([str(directory)])
    rows = list(csv.DictReader((directory / "report.csv").open()))
    assert [r["group"] for r in rows] == ["reward.alpha=[0.01,0.005]", "reward.alpha=[]"]
    assert all(r["seeds"] == "1" for r in rows)
    assert float(rows[0]["return"]) < 0
    assert (directory / "learning_curves.png").stat().st_size > 5_000
    assert "Not finished" not in (directory / "report.md").read_text()


@pytest.mark.slow
def test_report_says_which_runs_have_not_finished(tmp_path):
    directory = sweep(tmp_path, "seed=0,1")
    (directory / "1" / "metrics.json").unlink()
    main([str(directory)])
    text = (directory / "report.md").read_text()
    assert "| (all alike) | 1 |" in text
    assert "Not finished" in text and str(directory / "1") in text


@pytest.mark.slow
def test_optuna_search_of_two_trials(tmp_path):
    # hparams_search=optuna sets hydra.mode=MULTIRUN itself
    directory = sweep(tmp_path, "hparams_search=optuna", "hydra.sweeper.n_trials=2", multirun=False)
    results = (directory / "optimization_results.yaml").read_text()
    assert "best_params" in results and "algo.lr_actor" in results
    assert len([p for p in directory.iterdir() if p.is_dir() and p.name.isdigit()]) == 2


def test_report_on_a_missing_directory_exits_with_a_message(tmp_path, capsys):
    with pytest.raises(SystemExit) as stopped:
        main([str(tmp_path / "nowhere")])
    assert stopped.value.code == 2
    assert "not a directory" in capsys.readouterr().err
