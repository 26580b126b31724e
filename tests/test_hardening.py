"""Hardening: bad configs and files, kill and resume, numerical guards, determinism."""

from __future__ import annotations

import itertools
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import procrl.rl.train as train_module
from conftest import compose_config, run_main
from procrl import Controller
from procrl.files import BEST_FILE, CHECKPOINT_FILE, CONFIG_FILE, LOG_FILE, METRICS_FILE
from procrl.reports.evaluate import main as evaluate_main
from procrl.rl.pipeline import warn_unreachable_setpoints
from procrl.rl.train import TrainingDiverged, train
from procrl.train import cli as train_cli
from procrl.train import main as train_main

BAD_CONFIGS = [
    (["no_such_key=1"], "no_such_key"),
    (["network.hidden_size=0"], "network.hidden_size"),
    (["network.hidden_size=abc"], "network.hidden_size=abc: expected a whole number"),
    (["state.d_y=two"], "state.d_y=two: expected a whole number"),
    (["train.progress=maybe"], "train.progress=maybe: expected true or false"),
    (["seed=0,x"], "seed=x: expected a whole number"),
    (["network.num_layers=0"], "network.num_layers"),
    (["network=gru", "network.cell=rnn"], "network.cell"),
    (["algo=nope"], "algo"),
    (["plant.den=[0,1,-0.5]"], "plant.den"),
    (["plant.num=[]"], "plant.num"),
    (["plant.num=[1,2,3,4,5]"], "improper"),
    (["plant.u_min=40"], "plant.u_min"),
    (["plant.delay=-1"], "plant.delay"),
    (["plant.dt=null"], "plant.dt"),
    (["plant.den=[1,-1.5]"], "plant.allow_unstable=true structure=none"),
    (["reward.alpha=[0.001,0.01]"], "reward.alpha"),
    (["reward.alpha=[-0.01]"], "reward.alpha"),
    (["state.d_y=-1"], "state.d_y"),
    (["state.d_a=1.5"], "state.d_a"),
    # the velocity actor adds its increment to u_{t-1}, and integrates with k_i > 0
    (["network.actor=velocity", "state.d_a=0"], "state.d_a >= 1"),
    (["network.actor=velocity", "plant.num=[-0.05]", "setpoint.high=3"], "network.actor=absolute"),
    # the internal model needs a stable model of the plant; its trim a band
    (["plant.den=[1,-1.05]", "plant.allow_unstable=true"], "needs a stable model"),
    (["structure.trim_band=0"], "structure.trim_band"),
    (["structure.trim_gain=-1"], "structure.trim_gain"),
    (["network.actor=incremental"], "network.actor"),
    (["env.num_envs=0"], "env.num_envs"),
    (["env.max_steps=0"], "env.max_steps"),
    (["env.noise_std=-0.1"], "env.noise_std"),
    (["algo.lr_actor=0"], "algo.lr_actor"),
    (["algo.lr_critic=-1"], "algo.lr_critic"),
    (["algo.batch_size=0"], "algo.batch_size"),
    (["algo.buffer_size=10"], "algo.buffer_size"),
    (["algo.frames_per_batch=101"], "algo.frames_per_batch"),
    (["algo.loss.gamma=1.5"], "algo.loss.gamma"),
    (["algo.loss.gamma=1"], "algo.loss.gamma"),
    (["algo.grad_clip=0"], "algo.grad_clip"),
    (["train.progress=maybe"], "train.progress"),
    (["algo.loss.tau=0"], "algo.loss.tau"),
    (["algo.reward_scale=0"], "algo.reward_scale"),
    (["algo.policy_average=1.5"], "algo.policy_average"),
    (["train.total_frames=0"], "train.total_frames"),
    (["train.eval_every_frames=-5"], "train.eval_every_frames"),
    (["seed=-1"], "seed"),
    (["setpoint.low=4", "setpoint.high=1"], "setpoint.low"),
    (["exploration.sigma_init=-1"], "sigma"),
]


@pytest.mark.parametrize(
    ("overrides", "field"), BAD_CONFIGS, ids=[" ".join(o[0]) for o in BAD_CONFIGS]
)
def test_bad_config_ends_the_run_at_once_naming_the_field(tmp_path, overrides, field):
    """What ``procrl.train.cli`` meets, in the order it meets it: procrl's check of the
    overrides (keys, types), then train's own checks. Both end the command with exit 2 and
    one line (README; a few rows through the entry point: test_train's
    test_bad_input_ends_the_run_before_training_with_a_message); an error of hydra's own
    here would exit 1 with its text, and fails this test."""
    from procrl.cli import override_problem
    from procrl.config import ConfigError

    problem = override_problem("config", ["debug=smoke", *overrides])
    if problem is None:
        with pytest.raises(ConfigError) as error:
            train(compose_config(tmp_path, "debug=smoke", "logger=none", *overrides))
        problem = str(error.value)
    assert field in problem
    assert not (tmp_path / CHECKPOINT_FILE).exists()


def smoke_run(directory: Path) -> Path:
    train(compose_config(directory, "debug=smoke", "logger=none"))
    return directory


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    return smoke_run(tmp_path_factory.mktemp("finished"))


def corrupt(directory: Path, name: str) -> None:
    data = (directory / name).read_bytes()
    (directory / name).write_bytes(data[: len(data) // 3])


BAD_FILES = [
    "resume-missing",
    "resume-no-checkpoint",
    "resume-torn-checkpoint",
    "resume-foreign-checkpoint",
    "resume-config-of-another-version",
    "evaluate-torn-controller",
    "evaluate-foreign-controller",
]


@pytest.mark.parametrize("case", BAD_FILES)
def test_bad_files_end_with_a_clear_message(finished_run, tmp_path, monkeypatch, capsys, case):
    copy = tmp_path / "run"
    copy.mkdir()
    for item in finished_run.iterdir():
        if item.is_file():
            (copy / item.name).write_bytes(item.read_bytes())
    if case == "resume-missing":
        entry, argv, expected = train_main, [f"resume={tmp_path / 'nowhere'}"], "config.yaml"
    elif case == "resume-no-checkpoint":
        (copy / CHECKPOINT_FILE).unlink()
        entry, argv, expected = train_main, [f"resume={copy}"], "no checkpoint.pt"
    elif case == "resume-torn-checkpoint":
        corrupt(copy, CHECKPOINT_FILE)
        entry, argv, expected = train_main, [f"resume={copy}"], "cannot be read"
    elif case == "resume-foreign-checkpoint":  # a run of b2f0a34, before the two-stage critic
        content = torch.load(copy / CHECKPOINT_FILE, weights_only=True)
        content["loss"] = {
            k.replace(".module.0.module.", ".module.encoder.").replace(
                ".module.1.module.net.", ".module.head."
            ): v
            for k, v in content["loss"].items()
        }
        torch.save(content, copy / CHECKPOINT_FILE)
        entry, argv = train_main, [f"resume={copy}"]
        expected = "written by another procrl version"
    elif case == "resume-config-of-another-version":  # an option this procrl does not have
        config = (copy / CONFIG_FILE).read_text()
        (copy / CONFIG_FILE).write_text(config.replace("algo:\n", "algo:\n  n_steps: 1\n"))
        entry, argv = train_main, [f"resume={copy}"]
        expected = "algo.n_steps is not a setting of procrl"
    elif case == "evaluate-torn-controller":
        corrupt(copy, BEST_FILE)
        entry, argv, expected = evaluate_main, [f"run={copy}"], "not a readable procrl controller"
    else:
        torch.save({"weights": torch.ones(2)}, copy / BEST_FILE)
        entry, argv, expected = evaluate_main, [f"run={copy}"], "not a procrl controller"
    code, output = run_main(entry, [*argv, f"hydra.run.dir={tmp_path}"], monkeypatch, capsys)
    assert code != 0
    assert expected in output
    assert "Traceback" not in output


@pytest.mark.slow
def test_resuming_a_finished_run_reevaluates_it_without_training(
    finished_run, tmp_path, monkeypatch, capsys
):
    copy = tmp_path / "run"
    copy.mkdir()
    for item in finished_run.iterdir():
        if item.is_file():
            (copy / item.name).write_bytes(item.read_bytes())
    before = json.loads((copy / METRICS_FILE).read_text())
    monkeypatch.setattr(sys, "argv", ["procrl", f"resume={copy}", f"hydra.run.dir={tmp_path}"])
    train_main()  # returns: no SystemExit
    assert "procrl: trained" in capsys.readouterr().out
    after = json.loads((copy / METRICS_FILE).read_text())
    assert (after["frames"], after["updates"]) == (before["frames"], before["updates"])
    assert after["best"]["test"]["return"] == pytest.approx(before["best"]["test"]["return"])


@pytest.mark.slow
def test_nan_in_a_parameter_stops_the_run_and_keeps_the_last_good_files(tmp_path, monkeypatch):
    real_update, calls = train_module.update, {"n": 0}

    def poisoned_update(s, sample, update_actor):
        calls["n"] += 1
        if calls["n"] == 150:  # after the first checkpoint (frame 200 = update 100)
            with torch.no_grad():
                s.objective.critic_parameters()[0].fill_(math.nan)
        return real_update(s, sample, update_actor)

    monkeypatch.setattr(train_module, "update", poisoned_update)
    with pytest.raises(TrainingDiverged, match=r"non-finite at update \d+ \(frame \d+\)"):
        smoke_run(tmp_path)
    checkpoint = torch.load(tmp_path / CHECKPOINT_FILE, weights_only=True)
    assert all(torch.isfinite(v).all() for v in checkpoint["loss"].values())
    assert math.isfinite(Controller.load(tmp_path).step(y=0.0, setpoint=2.0))


@pytest.mark.slow
def test_same_seed_gives_identical_metrics_and_controller(tmp_path):
    first, second = smoke_run(tmp_path / "a"), smoke_run(tmp_path / "b")
    metrics = [json.loads((d / METRICS_FILE).read_text()) for d in (first, second)]
    assert metrics[0]["final"] == metrics[1]["final"]
    assert metrics[0]["best"] == metrics[1]["best"]
    controllers = [Controller.load(d) for d in (first, second)]
    for y in (0.0, 0.4, 1.3):
        assert controllers[0].step(y=y, setpoint=3.0) == controllers[1].step(y=y, setpoint=3.0)


def resume_to_the_end(run_dir: Path, total: int, monkeypatch, capsys) -> None:
    """``python -m procrl.train resume=<run_dir>`` through the command's entry point in
    this process (the resumes before it ran as processes), which must finish all
    ``total`` frames."""
    code, output = run_main(train_cli, [f"resume={run_dir}"], monkeypatch, capsys, cwd=run_dir)
    assert code == 0, output
    assert json.loads((run_dir / METRICS_FILE).read_text())["frames"] == total


def checkpoint_frames(run_dir: Path) -> int:
    return torch.load(run_dir / CHECKPOINT_FILE, weights_only=True)["progress"]["frames"]


def validations(run_dir: Path) -> int:
    """Validation lines in the run's train.log (appended to by every resume)."""
    log = run_dir / LOG_FILE
    return log.read_text().count("validation return") if log.exists() else 0


def wait_until(condition, process: subprocess.Popen, what: str) -> None:
    deadline = time.time() + 240
    while not condition():
        assert process.poll() is None, f"the run ended before {what}: {process.communicate()}"
        assert time.time() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


def stop_with(process: subprocess.Popen, stop: signal.Signals, run_dir: Path, total: int) -> int:
    """Send ``stop`` (SIGINT or SIGTERM): the run checkpoints, exits 130 and its last line
    says how to resume; returns the frame it stopped at."""
    process.send_signal(stop)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err, err
    assert lines[-1].startswith(f"procrl.train: stopped by {stop.name} at frame ")
    assert lines[-1].endswith(f"python -m procrl.train resume={run_dir}")
    stopped_at = checkpoint_frames(run_dir)
    assert 0 < stopped_at < total and f"at frame {stopped_at} of {total}" in lines[-1]
    assert f"stopped by {stop.name}" in (run_dir / LOG_FILE).read_text()
    return stopped_at


@pytest.mark.slow
def test_a_run_stopped_every_way_resumes_to_its_total_with_continuous_tensorboard(
    tmp_path, monkeypatch, capsys
):
    """One run through each way a run ends early, each time resumed: Ctrl-C (SIGINT) and
    SIGTERM stop it at a checkpoint of their own and say how to resume; SIGKILL loses
    what came after the last periodic checkpoint. It still ends at its total, with its
    tensorboard scalars continuous and the shipped controller the best validated."""
    total, python = 1600, (sys.executable, "-m", "procrl.train")
    start = [*python, "debug=smoke", f"hydra.run.dir={tmp_path}"]
    start += [f"train.total_frames={total}", "train.checkpoint_every_frames=400"]
    resume = [*python, f"resume={tmp_path}"]

    def launch(command: list[str]) -> subprocess.Popen:
        pipe = subprocess.PIPE
        return subprocess.Popen(command, cwd=tmp_path, stdout=pipe, stderr=pipe, text=True)

    process = launch(start)  # Ctrl-C after its first validation
    wait_until(lambda: validations(tmp_path) >= 1, process, "the first validation")
    interrupted_at = stop_with(process, signal.SIGINT, tmp_path, total)
    process = launch(resume)  # killed after its next periodic checkpoint
    wait_until(lambda: checkpoint_frames(tmp_path) > interrupted_at, process, "a checkpoint")
    time.sleep(0.5)  # die somewhere after it
    process.kill()
    process.communicate()
    killed_at = checkpoint_frames(tmp_path)
    assert interrupted_at < killed_at < total
    process = launch(resume)  # SIGTERM once it validates again
    seen = validations(tmp_path)
    wait_until(lambda: validations(tmp_path) > seen, process, "a validation after the kill")
    assert killed_at <= stop_with(process, signal.SIGTERM, tmp_path, total)
    resume_to_the_end(tmp_path, total, monkeypatch, capsys)
    events = EventAccumulator(str(tmp_path / "tensorboard")).Reload()
    for tag, interval in (("train/step_reward", 100), ("eval/return", 200)):
        steps = [e.step for e in events.Scalars(tag)]
        assert steps[-1] == total
        gaps = [b - a for a, b in itertools.pairwise(steps)]
        assert all(0 < gap <= interval for gap in gaps), (tag, steps)
    assert (
        Controller.load(tmp_path).metadata["validation_return"]
        >= max(e.value for e in events.Scalars("eval/return")) - 1e-4
    )


def test_unreachable_setpoints_give_a_warning(paper_plant):
    with pytest.warns(UserWarning, match="cannot be tracked"):
        warn_unreachable_setpoints(paper_plant, 0.0, 20.0)  # u_max 30 holds y <= 10.7
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_unreachable_setpoints(paper_plant, 0.0, 5.0)


def test_a_controller_file_with_the_critic_layers_field_still_loads(finished_run, tmp_path):
    content = torch.load(finished_run / BEST_FILE, weights_only=True)
    content["network"]["critic_layers"] = 1  # files of procrl 0.1.0 carry it
    torch.save(content, tmp_path / BEST_FILE)
    loaded, original = Controller.load(tmp_path), Controller.load(finished_run)
    assert loaded.step(y=0.5, setpoint=2.0) == original.step(y=0.5, setpoint=2.0)


def test_a_run_config_without_the_actor_field_resumes_with_the_papers_actor(finished_run, tmp_path):
    from procrl.rl.checkpoint import resume_config

    config = OmegaConf.load(finished_run / CONFIG_FILE)
    assert config.network.actor == "absolute"  # a run of this procrl names its actor
    assert config.structure.kind == "internal_model"  # and its structure
    config.network.actor = "velocity"
    (tmp_path / CONFIG_FILE).write_text(OmegaConf.to_yaml(config))
    assert resume_config(tmp_path).network.actor == "velocity"
    del config.network["actor"], config["structure"]
    (tmp_path / CONFIG_FILE).write_text(OmegaConf.to_yaml(config))
    older = resume_config(tmp_path)  # runs from before either: the paper's actor alone
    assert older.network.actor == "absolute" and older.structure.kind == "none"


def test_init_starts_from_the_trained_runs_networks_on_a_changed_plant(finished_run, tmp_path):
    from procrl.config import Settings
    from procrl.rl.train import start

    cfg = compose_config(tmp_path, "debug=smoke", "logger=none", f"init={finished_run}")
    cfg.plant.num = [0.0625]  # the trained run's plant with its gain 25 % higher
    s, progress, _ = start(cfg, Settings.from_config(cfg))
    s.collector.shutdown()
    trained = torch.load(finished_run / CHECKPOINT_FILE, weights_only=True)["loss"]
    mine = s.objective.loss.state_dict()
    assert mine.keys() == trained.keys()
    assert all(torch.equal(mine[k], trained[k]) for k in trained)  # actor, critic, targets
    assert progress.frames == 0  # a new run: its own budget, counters and buffer


def test_init_from_a_run_of_another_network_size_is_refused(
    finished_run, tmp_path, monkeypatch, capsys
):
    argv = [f"hydra.run.dir={tmp_path / 'run'}", "debug=smoke", f"init={finished_run}"]
    code, output = run_main(
        train_main, [*argv, "network.hidden_size=32"], pytest.MonkeyPatch(), capsys
    )
    assert code == 2
    assert "was trained with network.hidden_size=16" in output and "Traceback" not in output
    assert not (tmp_path / "run").exists()


def test_init_with_other_actuator_limits_is_refused(finished_run, tmp_path, monkeypatch, capsys):
    argv = [f"hydra.run.dir={tmp_path / 'run'}", "debug=smoke", f"init={finished_run}"]
    code, output = run_main(train_main, [*argv, "plant.u_max=40"], monkeypatch, capsys)
    assert code == 2
    assert "scales its networks with u_max=30" in output and "plant.u_max" in output
