"""procrl.evaluate: the CLI on a trained run, protocols, plant drift, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from conftest import compose_config, copy_of, run_main
from procrl.baselines.reference import OPTIMUM, PI, RL
from procrl.baselines.simc import SIMC, simc_pi
from procrl.config import load_run_config
from procrl.files import (
    CONF_DIR,
    CONFIG_FILE,
    EVALUATION_DIR,
    REPORT_FIGURE_FILE,
    REPORT_METRICS_FILE,
    REPORT_TABLE_FILE,
)
from procrl.plant.build import make_plant
from procrl.reports.comparison import gap_percent, markdown_table
from procrl.reports.evaluate import evaluate as evaluate_run
from procrl.rl.train import train

NO_BASELINES = ("baselines.pi=false", "baselines.optimum=false")


@pytest.fixture(scope="module")
def run_dir(paper_run, tmp_path_factory) -> Path:
    """The session's smoke run of the paper plant (``python -m procrl.train
    debug=smoke``), copied for this module's evaluations to write into."""
    return copy_of(paper_run, tmp_path_factory.mktemp("evaluate"))


def evaluate(*overrides: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "procrl.evaluate", *overrides],
        capture_output=True,
        text=True,
        timeout=300,
    )


def latest_report(run_dir: Path, name: str) -> tuple[dict, Path]:
    directory = sorted((run_dir / EVALUATION_DIR).glob(f"{name}-*"))[-1]
    return json.loads((directory / REPORT_METRICS_FILE).read_text()), directory


def test_gap_is_the_shortfall_in_percent_of_the_reference():
    assert gap_percent(-15.0, -10.0) == pytest.approx(50.0)
    assert gap_percent(-10.0, -10.0) == 0.0
    assert gap_percent(-9.0, -10.0) == pytest.approx(-10.0)


@pytest.mark.slow
def test_evaluate_compares_the_run_with_the_pi_and_the_optimum(run_dir):
    result = evaluate(f"run={run_dir}")
    assert result.returncode == 0, result.stderr
    report, directory = latest_report(run_dir, "test")
    controllers = report["controllers"]
    assert set(controllers) == {RL, PI, SIMC, OPTIMUM}
    assert controllers[OPTIMUM]["mean"]["return"] == pytest.approx(-13.73, abs=0.05)
    assert controllers[PI]["mean"]["return"] == pytest.approx(-15.38, abs=0.05)
    simc = simc_pi(make_plant(load_run_config(run_dir / CONFIG_FILE).plant))
    assert report["simc_gains"] == pytest.approx({"kp": simc.kp, "ki": simc.ki})
    assert controllers[SIMC]["mean"]["return"] < controllers[PI]["mean"]["return"]  # tuned wins
    for label in controllers:
        assert len(controllers[label]["episodes"]["iae"]) == 8
    assert report["gap_to_optimum_pct"][OPTIMUM] == 0.0
    assert report["gap_to_pi_pct"][RL] == pytest.approx(
        gap_percent(controllers[RL]["mean"]["return"], controllers[PI]["mean"]["return"])
    )
    assert (directory / REPORT_FIGURE_FILE).stat().st_size > 10_000
    assert (directory / REPORT_TABLE_FILE).read_text().strip() == markdown_table(report)
    assert "| optimum (knows the plant) |" in result.stdout
    # what it is doing while it works: the PI (this run recorded none), then the scoring
    assert "procrl.evaluate: tuning the PI on the run's training plant" in result.stderr
    assert (
        "procrl.evaluate: scoring the controller, the PI, the SIMC PI, the optimum (horizon "
        "30) on 8 episodes of 200 steps"
    ) in result.stderr


def evaluate_here(monkeypatch, capsys, *overrides: str) -> str:
    """``python -m procrl.evaluate <overrides>`` through its entry point, in this process
    (the command as a process: the test above); what it printed."""
    from procrl.evaluate import cli

    code, output = run_main(cli, list(overrides), monkeypatch, capsys)
    assert code == 0, output
    return output


@pytest.mark.slow
def test_evaluate_runs_a_setpoint_schedule_and_a_drifted_plant(run_dir, monkeypatch, capsys):
    schedule = "protocol.setpoints=[[1,4,2,5],[3,0.5,4.5,2]]"
    steps = ("protocol.name=steps", *NO_BASELINES)
    evaluate_here(monkeypatch, capsys, f"run={run_dir}", schedule, *steps)
    report, _ = latest_report(run_dir, "steps")
    assert len(report["controllers"][RL]["episodes"]["return"]) == 2
    # the paper plant with its gain 25 % higher: the optimum knows it, the PI does not
    gain125 = ("plant.num=[0.0625]", "protocol.name=gain125", "baselines.pi=false")
    evaluate_here(monkeypatch, capsys, f"run={run_dir}", *gain125)
    report, _ = latest_report(run_dir, "gain125")
    assert report["plant"]["num"] == [0.0625]
    assert report["controllers"][OPTIMUM]["mean"]["return"] > -13.73  # more gain, less effort


BAD_REQUESTS = {  # overrides (from the trained run and an empty folder), the message
    "missing-dir": (lambda run, tmp: [f"run={tmp / 'nowhere'}"], "is not a directory"),
    "no-controller": (lambda run, tmp: [f"run={tmp}"], "no controller file"),
    "no-such-key": (lambda run, tmp: [f"run={run}", "state.d_y=5"], "'state.d_y' is not a key"),
    "bad-protocol": (lambda run, tmp: [f"run={run}", "protocol.steps=0"], "protocol.steps"),
    "no-such-protocol": (
        lambda run, tmp: [f"run={run}", "protocol=nope"],
        "protocol=nope is not an option of protocol: available options in 'protocol': "
        "robustness, test",
    ),
    "bad-plant": (lambda run, tmp: [f"run={run}", "plant.den=[0,1]"], "leading zero"),
    "no-run": (lambda run, tmp: [], "run"),
}
# also through the command line (exit code, one line, no traceback): a key the config
# lacks, an option a group lacks, a missing run= and a bad value
ON_THE_COMMAND_LINE = ("no-such-key", "no-such-protocol", "no-run", "bad-plant")


@pytest.mark.parametrize("name", sorted(BAD_REQUESTS))
def test_bad_evaluation_requests_are_refused_with_a_message(run_dir, tmp_path, name):
    """What the command line prints (below): procrl's key check, then evaluate's own."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import MissingConfigException

    from procrl.cli import override_problem
    from procrl.reports.evaluate import EvaluationError

    make_overrides, message = BAD_REQUESTS[name]
    overrides = [*make_overrides(run_dir, tmp_path), *NO_BASELINES]
    problem = override_problem("evaluate", overrides)
    if problem is None:
        with pytest.raises((EvaluationError, MissingConfigException)) as error:
            with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
                cfg = compose("evaluate", overrides=overrides)
            evaluate_run(cfg, tmp_path / "evaluation", overrides)
        problem = str(error.value)
    assert message in problem
    assert not (tmp_path / "nowhere").exists()


@pytest.mark.parametrize("name", ON_THE_COMMAND_LINE)
def test_bad_evaluation_requests_end_with_a_message(run_dir, tmp_path, monkeypatch, capsys, name):
    """Through the command's entry point: exit 2 and procrl's one line, no folder."""
    from procrl.evaluate import cli

    make_overrides, message = BAD_REQUESTS[name]
    argv = [*make_overrides(run_dir, tmp_path), *NO_BASELINES]
    code, output = run_main(cli, argv, monkeypatch, capsys)
    assert code == 2, output
    lines = output.strip().splitlines()
    assert lines[-1].startswith("procrl.evaluate: ") and message in output, output
    assert "HYDRA_FULL_ERROR" not in output
    assert not (tmp_path / "nowhere").exists()


@pytest.mark.slow
def test_plant_overrides_change_the_runs_own_plant_not_the_default_one(tmp_path):
    from hydra import compose, initialize_config_dir

    run = tmp_path / "run"
    train(compose_config(run, "debug=smoke", "logger=none", "plant=fopdt"))
    overrides = [f"run={run}", "plant.num=[0.6]", *NO_BASELINES]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=overrides)
    report = evaluate_run(cfg, tmp_path / "evaluation", overrides)
    fopdt = compose_config(run, "plant=fopdt", "plant.num=[0.6]").plant
    expected = make_plant(fopdt)  # the run's first order plus dead time, its gain changed
    assert report["plant"] == {
        "num": list(expected.num),
        "den": list(expected.den),
        "delay": expected.delay,
    }
    assert report["plant"]["delay"] == 3  # fopdt's dead time, not the paper plant's 0
    assert expected.steady_state_gain == pytest.approx(0.6)


@pytest.mark.slow
def test_the_robustness_protocol_writes_its_table_and_heat_map(run_dir, monkeypatch, capsys):
    small = ("protocol.gains=[0.75,1.25]", "protocol.time_constants=[1.0]", "protocol.delays=[0]")
    out = evaluate_here(
        monkeypatch,
        capsys,
        f"run={run_dir}",
        "protocol=robustness",
        *small,
        "baselines.optimum=false",
    )
    directory = sorted((run_dir / EVALUATION_DIR).glob("robustness-*"))[-1]
    report = json.loads((directory / "robustness.json").read_text())
    assert [row["cell"] for row in report["cells"]] == [
        "gain ×0.75, time constant ×1, dead time +0",
        "gain ×1.25, time constant ×1, dead time +0",
        "output step +0.5",
        "input step +1.4",
    ]
    assert (directory / "robustness.png").stat().st_size > 10_000
    assert "| output step +0.5 |" in out and "ss err" in out
    assert "procrl vs SIMC [%]" in out and "identified" not in out  # a typed plant: no region


@pytest.mark.slow
def test_an_identified_run_also_drifts_over_its_uncertainty_region(
    run_dir, tmp_path, monkeypatch, capsys
) -> None:
    """A run whose plant names the identification it came from (plant.identification,
    as procrl.identify writes it): the grid and the ends of its randomize ranges."""
    identified = copy_of(run_dir, tmp_path)
    region = {"gain": [0.9, 1.1], "time_constant": None, "delay": [0, 1]}
    (tmp_path / "identification.json").write_text(json.dumps({"randomize": region}))
    config = OmegaConf.load(identified / CONFIG_FILE)
    config.plant.identification = str(tmp_path / "identification.json")
    OmegaConf.save(config, identified / CONFIG_FILE)
    small = ("protocol.gains=[1.0]", "protocol.time_constants=[1.0]", "protocol.delays=[0]")
    out = evaluate_here(
        monkeypatch,
        capsys,
        f"run={identified}",
        "protocol=robustness",
        *small,
        "protocol.output_step=0",
        "protocol.input_step=0",
        "baselines.optimum=false",
    )
    directory = sorted((identified / EVALUATION_DIR).glob("robustness-*"))[-1]
    report = json.loads((directory / "robustness.json").read_text())
    assert len(report["cells"]) == 1
    assert report["identified_region"]["ranges"] == region
    cells = [
        (r["gain"], r["time_constant"], r["delay"]) for r in report["identified_region"]["cells"]
    ]
    assert cells == [
        (0.9, 1.0, 0),
        (1.0, 1.0, 0),
        (1.1, 1.0, 0),
        (0.9, 1.0, 1),
        (1.0, 1.0, 1),
        (1.1, 1.0, 1),
    ]
    assert "the identified uncertainty region" in out
