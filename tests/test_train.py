"""Training: config composition, every config option, in-process and CLI runs, bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensordict.nn import TensorDictModule
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from conftest import PAPER, compose_config, run_main
from procrl import Controller
from procrl.config import Settings, build
from procrl.files import BEST_FILE, CHECKPOINT_FILE, CONF_DIR, FINAL_FILE, LOG_FILE, METRICS_FILE
from procrl.plant.build import make_plant, make_structure, window_inputs
from procrl.plant.env import make_eval_env
from procrl.plant.lti import PlantSpec
from procrl.plant.transforms import policy_keys
from procrl.rl.checkpoint import Progress
from procrl.rl.pipeline import make_policy_average
from procrl.rl.pipeline import setup as build_setup
from procrl.rl.train import _progress_fields, learn, train

config = compose_config


def setup(cfg):
    return build_setup(cfg, Settings.from_config(cfg))


def options() -> list[tuple[str, str]]:
    return [
        (group.name, option.stem)
        for group in sorted(CONF_DIR.iterdir())
        # hydra's own groups, and security: procrl.serve's and procrl.plant_server's
        if group.is_dir() and group.name not in ("hydra", "security")
        for option in sorted(group.glob("*.yaml"))
    ]


# (overrides, LSTM units, actor learning rate, episodes of 200 steps)
RECIPES = [
    ((), 150, 3e-4, 200),  # recipe=full
    (("recipe=quick",), 64, 1e-3, 150),
    (("experiment=paper",), 150, 3e-4, 300),  # the paper's network and budget
]


@pytest.mark.parametrize(("overrides", "units", "lr_actor", "episodes"), RECIPES)
def test_default_config_is_the_papers_setup(tmp_path, overrides, units, lr_actor, episodes):
    cfg = config(tmp_path, *overrides)
    assert list(cfg.plant.num) == [0.05] and list(cfg.plant.den) == [1, -0.86, 0, 0]
    assert (cfg.setpoint.low, cfg.setpoint.high, cfg.setpoint.integer) == (0, 5, True)
    assert cfg.network.hidden_size == units and build(cfg.network).cell == "lstm"
    assert cfg.algo.lr_actor == lr_actor
    # d_a from the plant's dead time: the paper's two inputs in flight, predicted or not
    plant = make_plant(cfg.plant)
    assert cfg.state.d_y == 2 and cfg.state.d_a is None
    assert window_inputs(None, plant, make_structure(cfg.structure, plant)) == 2
    assert list(cfg.reward.alpha) == [0.01, 0.005]
    # the paper's actor (it outputs u itself) in both; procrl's default puts it inside the
    # internal model, experiment=paper is the paper's method: the actor alone
    assert cfg.network.actor == "absolute" and cfg.warm_start is None
    assert cfg.structure.kind == ("none" if "experiment=paper" in overrides else "internal_model")
    ranges = ("gain", "time_constant", "delay")
    assert all(cfg.plant.randomize[k] is None for k in ranges)  # the nominal plant
    assert cfg.train.total_frames == episodes * cfg.env.max_steps


# options that need more than themselves: the reactor's set-points in its reachable range
# (alone, plant=cstr keeps the paper's 0…5, which it refuses by name)
WITH_PAPERS_ACTOR: dict[tuple[str, str], tuple[str, ...]] = {
    ("plant", "cstr"): ("setpoint=uniform", "setpoint.low=0.85", "setpoint.high=0.91"),
}


@pytest.mark.parametrize(("group", "option"), options())
def test_every_option_of_every_group_builds_and_learns(tmp_path, group, option):
    extra = WITH_PAPERS_ACTOR.get((group, option), ())
    cfg = config(tmp_path, f"{group}={option}", "debug=smoke", *extra)
    s = setup(cfg)
    batch = next(iter(s.collector))  # one collected batch, then its updates
    s.collector.shutdown()
    progress = Progress()
    actor_before = [p.detach().clone() for p in s.objective.actor_parameters()]
    critic_before = [p.detach().clone() for p in s.objective.critic_parameters()]
    scalars = learn(s, batch, progress)
    assert progress.frames == batch.numel() > 0
    assert progress.updates == int(batch.numel() * cfg.algo.updates_per_frame) > 0
    losses = {k: v for k, v in scalars.items() if k.startswith("loss/")}
    assert "loss/critic" in losses and all(map(math.isfinite, losses.values())), scalars
    # the updates moved both networks, and the exploring actor stayed in the input limits
    for before, now in (
        (actor_before, s.objective.actor_parameters()),
        (critic_before, s.objective.critic_parameters()),
    ):
        assert any(not torch.equal(b, p.detach()) for b, p in zip(before, now, strict=True))
    u_min, u_max = (torch.tensor(OmegaConf.to_container(cfg.plant)[k]) for k in ("u_min", "u_max"))
    assert bool(((batch["action"] >= u_min) & (batch["action"] <= u_max)).all())


def test_plant_override_builds_that_plant(tmp_path):
    s = setup(config(tmp_path, "plant.num=[0.1]", "plant.den=[1,-1.2,0.35]", "debug=smoke"))
    plant = s.evaluator.protocol_envs[0][0].base_env.plant
    assert plant.num == (0.1,) and plant.den == (1.0, -1.2, 0.35)
    assert plant.steady_state_gain == pytest.approx(0.1 / 0.15)
    s.collector.shutdown()


@pytest.mark.slow
def test_train_runs_in_process_with_the_smoke_budget(tmp_path):
    cfg = config(tmp_path, "debug=smoke", "logger=none")
    metrics = train(cfg)
    assert metrics["frames"] == 400
    assert metrics["updates"] == 400 * cfg.algo.updates_per_frame  # from the first batch on
    for name in (METRICS_FILE, CHECKPOINT_FILE, BEST_FILE, FINAL_FILE, LOG_FILE):
        assert (tmp_path / name).is_file()
    log = (tmp_path / LOG_FILE).read_text()
    assert "frames 400: validation return" in log and "procrl: trained 400 frames" in log
    written = json.loads((tmp_path / METRICS_FILE).read_text())
    assert written["best"]["test"]["return"] == pytest.approx(metrics["best"]["test"]["return"])
    assert len(written["final"]["test_episodes"]["iae"]) == 8
    # the best controller is the one with the highest validation return seen
    assert metrics["best"]["validation"]["return"] >= metrics["final"]["validation"]["return"]


def test_target_networks_move_by_tau_toward_the_trained_ones(tmp_path):
    s = setup(config(tmp_path, "debug=smoke"))
    loss, tau = s.objective.loss, 0.005
    sources = {n: getattr(loss, n) for n in ("actor_network_params", "value_network_params")}
    with torch.no_grad():
        for params in sources.values():
            for p in params.values(True, True):
                if p.requires_grad:
                    p.add_(1.0)
    before = {n: getattr(loss, f"target_{n}").clone() for n in sources}
    s.objective.target_updater.step()
    moved = 0
    for name, params in sources.items():
        target = getattr(loss, f"target_{name}")
        for key in params.keys(True, True):
            if params[key].requires_grad:
                expected = before[name][key].lerp(params[key].data, tau)
                assert torch.allclose(target[key], expected), (name, key)
                moved += 1
    assert moved == len(s.objective.actor_parameters()) + len(s.objective.critic_parameters())
    s.collector.shutdown()


@pytest.mark.parametrize(
    ("exploration", "scale"),
    # after the first 100 of 400 frames (annealing over the run), actuator range 40:
    # Gaussian std 0.05 → 0.005 of the range; OU: sigma 0.1 of the range × eps, 1 → 0.1
    [("gaussian", 40 * (0.05 - 0.045 * 0.25)), ("ou", 40 * 0.1 * (1 - 0.9 * 0.25))],
)
def test_each_exploration_noise_trains_and_logs_its_annealed_scale(tmp_path, exploration, scale):
    cfg = config(tmp_path, "debug=smoke", f"exploration={exploration}")
    s = setup(cfg)
    batch = next(iter(s.collector))
    s.collector.shutdown()
    progress = Progress()
    scalars = learn(s, batch, progress)
    assert progress.updates == 50
    assert scalars["train/sigma"] == pytest.approx(scale, rel=1e-5)
    assert torch.isfinite(torch.tensor(scalars["loss/critic"]))


def test_q_diagnostics_and_step_reward_are_logged_from_the_first_batch(tmp_path):
    cfg = config(tmp_path, "debug=smoke")
    s = setup(cfg)
    batch = next(iter(s.collector))
    s.collector.shutdown()
    scalars = learn(s, batch, Progress())
    # Q of the stored (scaled) reward: negative, the target near the prediction's scale
    assert scalars["loss/q_pred"] < 0.5 and math.isfinite(scalars["loss/q_target"])
    expected = batch["next", "reward"].mean().item()
    assert scalars["train/step_reward"] == pytest.approx(expected)
    assert "train/episode_return" not in scalars  # no episode has ended after 25 steps


def test_policy_average_is_torchs_ema_of_the_actor_weights():
    actor = torch.nn.Linear(2, 1)
    average = make_policy_average(actor, 0.9)
    assert isinstance(average, AveragedModel)
    for step in range(3):
        with torch.no_grad():
            actor.weight.fill_(float(step + 1))
        average.update_parameters(actor)
    # the first update copies, then avg <- 0.9 avg + 0.1 new: 1, 1.1, 1.29
    assert average.module.weight[0, 0].item() == pytest.approx(1.29)
    assert make_policy_average(actor, 0.0) is None
    reference = AveragedModel(actor, multi_avg_fn=get_ema_multi_avg_fn(0.9))
    assert list(average.state_dict()) == list(reference.state_dict())  # checkpoint layout


def test_policy_average_warmup_follows_the_early_actor_then_reaches_the_decay():
    actor = torch.nn.Linear(1, 1, bias=False)
    average = make_policy_average(actor, 0.5, warmup=True)
    expected = 0.0
    for step in range(8):
        with torch.no_grad():
            actor.weight.fill_(float(step))
        if step > 0:  # after n updates: avg <- d avg + (1 - d) new, d = min(0.5, (1+n)/(10+n))
            d = min(0.5, (1 + step) / (10 + step))
            expected = d * expected + (1 - d) * step
        average.update_parameters(actor)
        assert average.module.weight.item() == pytest.approx(expected, rel=1e-6), step
    assert (1 + 7) / (10 + 7) < 0.5 < (1 + 9) / (10 + 9)  # the decay was reached at n = 8


@pytest.mark.slow
def test_with_a_policy_average_the_average_is_what_is_evaluated_and_saved(tmp_path):
    train(config(tmp_path, "debug=smoke", "logger=none", "algo.policy_average=0.99"))
    saved = torch.load(tmp_path / CHECKPOINT_FILE, weights_only=True)["policy_average"]
    final = Controller.load(tmp_path / FINAL_FILE).actor.state_dict()
    assert final.keys() and all(
        torch.equal(value, saved[f"module.{name}"]) for name, value in final.items()
    )
    actor = torch.load(tmp_path / CHECKPOINT_FILE, weights_only=True)["loss"]
    weight = "actor_network_params.module.head.weight"
    assert not torch.equal(actor[weight], saved["module.head.weight"])  # not the raw actor


@pytest.mark.slow
@pytest.mark.parametrize(
    "overrides",
    [("network.actor=velocity", "structure=none"), ("structure=none",), ()],
    ids=["velocity", "absolute", "absolute-in-internal-model"],
)
def test_controller_returns_what_the_trained_actor_returns(tmp_path, overrides):
    """Exactly for an actor alone; inside the internal model to float32 rounding (the env
    steps the model in float32, the controller in float64)."""
    train(config(tmp_path, "debug=smoke", "logger=none", *overrides))
    ctrl = Controller.load(tmp_path)
    assert ctrl.spec.actor == ("velocity" if "network.actor=velocity" in overrides else "absolute")
    assert (ctrl.model is None) == bool(overrides)
    env = make_eval_env(
        ctrl_plant(),
        [3.0],
        d_y=ctrl.d_y,
        d_a=ctrl.d_a,
        padding=ctrl.spec.window_padding,
        model=ctrl.model,
    )
    actor = TensorDictModule(ctrl.actor, in_keys=policy_keys(ctrl.d_a), out_keys=["action"])
    with torch.no_grad():
        rollout = env.rollout(60, actor, break_when_any_done=False)
    ctrl.reset()
    stepped = [ctrl.step(y=y, setpoint=3.0) for y in rollout["y"][0, :, 0].tolist()]
    expected = rollout["action"][0, :, 0].tolist()
    assert stepped == (expected if overrides else pytest.approx(expected, abs=4e-4))


def ctrl_plant():
    return PlantSpec(**PAPER)


def run_cli(tmp_path: Path, *overrides: str, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "procrl.train", f"run_dir={tmp_path}", *overrides],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.slow
def test_cli_trains_with_overrides_and_writes_tensorboard_checkpoint_and_controller(tmp_path):
    result = run_cli(
        tmp_path,
        "debug=smoke",
        "plant.num=[0.1]",
        "plant.den=[1,-1.2,0.35]",
        "seed=3",
        "network.hidden_size=8",
        "algo.lr_actor=5e-4",
        "train.eval_every_frames=100",
    )
    assert result.returncode == 0, result.stderr
    assert "Controller.load" in result.stdout and "tensorboard --logdir" in result.stdout
    assert "Warning" not in result.stderr, result.stderr  # a normal run warns of nothing
    events = EventAccumulator(str(tmp_path / "tensorboard")).Reload()
    tags = events.Tags()["scalars"]
    for tag in (
        "eval/return",
        "eval/iae",
        "eval/tv",
        "eval/test_return",
        "loss/critic",
        "loss/actor",
        "loss/q_pred",
        "loss/q_target",
        "train/step_reward",
        "time/fps",
    ):
        assert tag in tags, tag
    # every 100 frames (each batch); the figure at the first evaluation, then at every
    # tenth (none in 400 frames), and at the last
    assert [e.step for e in events.Scalars("eval/return")] == [100, 200, 300, 400]
    assert [e.step for e in events.Images("eval/tracking")] == [100, 400]
    assert (tmp_path / CHECKPOINT_FILE).is_file()
    ctrl = Controller.load(tmp_path / BEST_FILE)
    assert ctrl.spec.hidden_size == 8
    assert isinstance(ctrl.step(y=0.0, setpoint=2.0), float)


BAD_INPUT = [
    (["netwrk.hidden_size=64"], "did you mean 'network.hidden_size'"),
    (["algo.lr_actr=1e-3"], "did you mean 'algo.lr_actor'"),
    (["network.hidden_size=0"], "network.hidden_size"),
    (["algo=nope"], "algo"),
    (["plant.den=[0,1,-0.5]"], "leading zero"),
    (["reward.alpha=[0.001,0.01]"], "reward.alpha"),
    (["state.d_y=-1"], "state.d_y"),
    (["env.num_envs=3"], "algo.frames_per_batch = 100 must be a multiple of env.num_envs"),
    (["train.total_frames=abc"], "train.total_frames"),
    (["state.d_y=two"], "state.d_y=two: expected a whole number"),
    # the velocity actor needs u_{t-1}: both ways out are named
    (
        ["network.actor=velocity", "state.d_a=0"],
        "set state.d_a >= 1, or use network.actor=absolute",
    ),
]
# the rows also run through the command's entry point (exit code, no run folder): a
# mistyped key, a bad value, a bad group option, a value of the wrong type and a refusal
# of the velocity actor
ON_THE_COMMAND_LINE = (0, 2, 3, 9, 10)


@pytest.mark.parametrize(("overrides", "message"), BAD_INPUT)
def test_bad_input_is_refused_before_any_work_with_a_message(tmp_path, overrides, message):
    """What the command line prints (below): procrl's key check, the schema's refusal
    while hydra composes (a wrong type), then train's checks."""
    from hydra.errors import ConfigCompositionException, MissingConfigException

    from procrl.cli import override_problem
    from procrl.config import ConfigError

    run_dir = tmp_path / "run"
    problem = override_problem("config", overrides)
    if problem is None:
        refusals = (ConfigError, MissingConfigException, ConfigCompositionException)
        with pytest.raises(refusals) as error:
            train(config(run_dir, "debug=smoke", *overrides))
        problem = f"{error.value} {error.value.__cause__ or ''}"
    assert message in problem
    assert not run_dir.exists()  # nothing written


@pytest.mark.parametrize(("overrides", "message"), [BAD_INPUT[k] for k in ON_THE_COMMAND_LINE])
def test_bad_input_ends_the_run_before_training_with_a_message(
    tmp_path, monkeypatch, capsys, overrides, message
):
    from procrl.train import cli

    run_dir = tmp_path / "run"
    argv = [f"hydra.run.dir={run_dir}", "debug=smoke", *overrides]
    code, output = run_main(cli, argv, monkeypatch, capsys)
    assert code == 2, output
    lines = output.strip().splitlines()  # procrl's one line, nothing of hydra's
    assert len(lines) == 1 and lines[0].startswith("procrl.train: "), output
    assert message in output
    assert not run_dir.exists()  # a rejected config leaves no run folder behind


@pytest.mark.slow
def test_warm_start_pi_starts_the_velocity_actor_at_the_tuned_pi(tmp_path):
    """With its last layer's weights at zero, the first actor is the PI step
    ``u_{t-1} + k_i e_t + k_p (e_t - e_{t-1})`` of the tuned PI (warm_start=pi), or of
    the fixed sluggish gains 0.25 and 0.05 actuator spans per set-point scale (null)."""
    from procrl.baselines.pi import tune_pi
    from procrl.plant.protocol import tuning_setpoints

    pi = tune_pi(ctrl_plant(), tuning_setpoints(0, 5))
    window = torch.tensor([[[1.0, 2.0], [1.5, 1.5], [1.8, 1.2]]])  # (y, e): e_t = 1.2
    history = torch.tensor([[[4.0], [6.0]]])  # u_{t-2}, u_{t-1}
    for warm_start, (k_p, k_i) in (("pi", (pi.kp, pi.ki)), ("null", (0.25 * 8, 0.05 * 8))):
        s = setup(
            config(tmp_path, "debug=smoke", "network.actor=velocity", f"warm_start={warm_start}")
        )
        s.collector.shutdown()
        last = [m for m in s.actor.modules() if isinstance(m, torch.nn.Linear)][-1]
        with torch.no_grad():
            last.weight.zero_()
            u = s.actor(window, history).item()
        assert u == pytest.approx(6.0 + k_i * 1.2 + k_p * (1.2 - 1.5), rel=1e-5), warm_start


def test_a_bug_inside_training_raises_with_its_traceback(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise ValueError("a bug, not a configuration error")

    monkeypatch.setattr("procrl.rl.train.update", broken)
    with pytest.raises(ValueError, match="a bug"):
        train(config(tmp_path, "debug=smoke", "logger=none"))


def test_the_progress_bar_shows_numbers_from_the_first_batch():
    progress = Progress()
    fields = _progress_fields({"train/step_reward": -3.21}, progress)
    assert fields == {"reward/step": "-3.210"}  # no nan before the first episode ends
    progress.episode_return, progress.latest_validation_return = -250.0, -200.5
    fields = _progress_fields({"train/step_reward": -1.0}, progress)
    assert fields == {"reward/step": "-1.000", "episode_return": "-250.0", "eval_return": "-200.50"}


def test_a_plant_family_trains_and_evaluation_keeps_the_nominal_plant(tmp_path):
    cfg = config(tmp_path, "debug=smoke", "plant.randomize.gain=[0.8,1.2]")
    s = setup(cfg)
    assert s.collector.env.base_env.randomize.gain == (0.8, 1.2)  # trained on the family
    batch = next(iter(s.collector))
    s.collector.shutdown()
    progress = Progress()
    scalars = learn(s, batch, progress)
    assert progress.updates == 50 and math.isfinite(scalars["loss/critic"])
    for env, _ in s.evaluator.protocol_envs:
        assert env.base_env.randomize is None  # scored on the nominal plant


def test_td3_steps_the_actor_and_the_targets_every_second_update(tmp_path):
    cfg = config(tmp_path, "debug=smoke", "algo=td3")
    s = setup(cfg)
    batch = next(iter(s.collector))
    s.collector.shutdown()
    targets_before = s.objective.loss.target_actor_network_params.clone()
    learn(s, batch, Progress())  # 50 updates
    actor_steps = {int(v["step"]) for v in s.optimizers.actor.state.values()}
    critic_steps = {int(v["step"]) for v in s.optimizers.critic.state.values()}
    assert actor_steps == {25} and critic_steps == {50}
    moved = s.objective.loss.target_actor_network_params
    assert not all(
        torch.equal(a, b)
        for a, b in zip(moved.values(True, True), targets_before.values(True, True), strict=True)
    )


@pytest.mark.slow
def test_in_a_sweep_a_rejected_job_fails_alone_and_the_others_run(tmp_path, monkeypatch, capsys):
    """A multirun through the command's entry point, in this process (hydra's basic
    launcher runs its jobs here; a sweep as a process: test_report's launcher tests)."""
    from procrl.train import cli

    sweep = tmp_path / "sweep"
    argv = ["-m", "debug=smoke", "algo.batch_size=0,32", f"hydra.sweep.dir={sweep}"]
    code, err = run_main(cli, argv, monkeypatch, capsys, cwd=tmp_path)
    assert code == 0  # the sweep went on
    assert "algo.batch_size must be an integer >= 1, got 0" in err
    assert "Traceback" not in err
    assert not (sweep / "0").exists() and (sweep / "1" / METRICS_FILE).is_file()


@pytest.mark.slow
def test_a_run_tunes_its_pi_once_and_records_the_gains_it_was_judged_with(tmp_path, monkeypatch):
    """The warm start and the end-of-run comparison share one tuned PI, and
    metrics.json records its gains for evaluate, robustness_report and export."""
    import procrl.baselines.pi as pi
    from procrl.reports.comparison import judge_run

    tuned = []
    real = pi.tune_pi

    def counted(*args, **kwargs):
        tuned.append(args)
        return real(*args, **kwargs)

    import procrl.reports.comparison as comparison
    import procrl.rl.pipeline as pipeline

    monkeypatch.setattr(pi, "tune_pi", counted)
    for module in (comparison, pipeline):  # a tuning wherever a module would bind the name
        monkeypatch.setattr(module, "tune_pi", counted, raising=False)
    cfg = compose_config(
        tmp_path,
        "debug=smoke",
        "logger=none",
        "network.actor=velocity",
        "warm_start=pi",
        "train.baselines=true",
    )
    metrics = train(cfg, judge=judge_run)
    assert len(tuned) == 1
    assert metrics["pi"] == metrics["comparison"]["pi_gains"] == pi.recorded_gains(tmp_path)
    assert metrics["pi"]["kp"] > 0 and metrics["pi"]["ki"] > 0
    # beside it the SIMC PI of the plant's FOPDT, scored on the same test
    comparison = metrics["comparison"]
    assert comparison["simc_gains"]["kp"] == pytest.approx(3.71, abs=0.01)  # the paper plant
    assert set(comparison["gap_to_simc_pct"]) == set(comparison["mean"])


def test_a_time_budget_stops_the_run_and_ships_its_best_controller(tmp_path, monkeypatch, capsys):
    """train.time_budget_s: the run stops by itself long before train.total_frames,
    evaluates the actor it has, checkpoints (resume= continues it) and ships the best
    validated controller; the summary and metrics.json say it stopped on the budget."""
    from procrl.train import cli

    argv = [
        "debug=smoke",
        "logger=none",
        "train.total_frames=1000000",
        "train.time_budget_s=2",
        f"run_dir={tmp_path}",
    ]
    code, out = run_main(cli, argv, monkeypatch, capsys)
    assert code == 0, out
    assert "stopped      on the time budget (train.time_budget_s=2)" in out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["stopped_on"] == "time_budget" and metrics["time_budget_s"] == 2.0
    assert 0 < metrics["frames"] < 1_000_000 and metrics["wall_time_s"] >= 2.0
    shipped = Controller.load(tmp_path)
    assert shipped.metadata["frames"] <= metrics["frames"]
    # the noise annealed by the budget's seconds (test_a_time_budget_anneals_the_noise…),
    # at least as far as the frames collected, and the checkpoint holds where it is
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    annealed = state["progress"]["annealed_frames"]
    assert annealed >= metrics["frames"]
    sigma_init, sigma_end = 0.05 * 40, 0.005 * 40  # the paper plant: u in [-10, 30]
    expected = sigma_init + (sigma_end - sigma_init) * min(annealed / 1_000_000, 1.0)
    assert float(state["exploration"]["sigma"]) == pytest.approx(expected, rel=1e-5)
    refused = ["debug=smoke", "train.time_budget_s=0", f"run_dir={tmp_path / 'refused'}"]
    code, out = run_main(cli, refused, monkeypatch, capsys)
    assert code == 2 and "train.time_budget_s must be a finite number > 0, got 0" in out
    assert not (tmp_path / "refused").exists()


def test_a_validation_plateau_stops_the_run_and_ships_its_best_controller(
    tmp_path, monkeypatch, capsys
):
    """train.plateau_frames: with no update (all frames random), the greedy policy and its
    validation return never change, so the run stops plateau_frames after its first
    evaluation, ships that evaluation's controller and says why it stopped."""
    from procrl.train import cli

    argv = [
        "debug=smoke",
        "logger=none",
        "train.total_frames=100000",
        "train.eval_every_frames=100",
        "train.plateau_frames=300",
        "algo.init_random_frames=100000",
        f"run_dir={tmp_path}",
    ]
    code, out = run_main(cli, argv, monkeypatch, capsys)
    assert code == 0, out
    assert (
        "stopped      on a plateau: no better validation return in train.plateau_frames=300" in out
    )
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["stopped_on"] == "plateau" and metrics["plateau_frames"] == 300
    assert metrics["frames"] == 400 and metrics["updates"] == 0
    assert Controller.load(tmp_path).metadata["frames"] == 100
    refused = ["debug=smoke", "train.plateau_frames=0", f"run_dir={tmp_path / 'refused'}"]
    code, out = run_main(cli, refused, monkeypatch, capsys)
    assert code == 2 and "train.plateau_frames" in out and "got 0" in out
    assert not (tmp_path / "refused").exists()


@pytest.mark.parametrize("kind", ["gaussian", "ou"])
def test_the_noise_set_at_a_frame_count_is_where_its_anneal_gets_frame_by_frame(tmp_path, kind):
    """set_annealed (what a time budget anneals by): the Gaussian's sigma and the OU
    process's factor after N frames in one call equal TorchRL's N single steps, and
    stay at the end value past the annealing frames: the run's train.total_frames."""
    from procrl.rl.agents import noise_module, noise_sigma, set_annealed

    cfg = config(tmp_path, "debug=smoke", f"exploration={kind}", "train.total_frames=500")
    stepped, jumped = (noise_module(setup(cfg).policy) for _ in range(2))
    assert stepped.annealing_num_steps == 500
    start, done = noise_sigma(stepped), 0
    for frames in (1, 137, 499, 10_000):
        stepped.step(frames - done)
        set_annealed(jumped, frames)
        done = frames
        assert noise_sigma(jumped) == pytest.approx(noise_sigma(stepped), rel=1e-5)
    assert noise_sigma(jumped) < 0.5 * start


def test_a_time_budget_anneals_the_noise_by_the_budgets_used_fraction(tmp_path):
    """anneal: by the frames collected without a budget; with one, as far as the used
    fraction of it when that is further along (never past the end, never back)."""
    from procrl.rl.agents import noise_module, noise_sigma
    from procrl.rl.train import anneal

    cfg = config(tmp_path, "debug=smoke", "train.total_frames=10000")
    noise, progress = noise_module(setup(cfg).policy), Progress()
    start, end = noise_sigma(noise), 0.005 * 40

    def at(frames: int) -> float:
        return start + (end - start) * min(frames / 10_000, 1.0)

    anneal(noise, progress, 100, None)
    assert progress.annealed_frames == 100 and noise_sigma(noise) == pytest.approx(at(100))
    anneal(noise, progress, 100, 0.5)  # half the budget used: half the anneal
    assert progress.annealed_frames == 5000 and noise_sigma(noise) == pytest.approx(at(5000))
    anneal(noise, progress, 100, 0.1)  # frames further along than the budget's fraction
    assert progress.annealed_frames == 5100 and noise_sigma(noise) == pytest.approx(at(5100))
    anneal(noise, progress, 100, 3.0)  # past the budget: the end of the anneal
    assert progress.annealed_frames == 10_000 and noise_sigma(noise) == pytest.approx(end)
