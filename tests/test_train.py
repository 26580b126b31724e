"""Training: config composition, every config option, in-process and CLI runs, bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensordict.nn import TensorDictModule
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from procrl import Controller
from procrl.checkpoint import Progress
from procrl.data import PrioritizedSampler, update_samples
from procrl.envs import make_eval_env
from procrl.train import (
    CHECKPOINT_FILE,
    METRICS_FILE,
    learn,
    make_policy_average,
    setup,
    train,
)
from procrl.transforms import policy_keys

CONF = Path(__file__).resolve().parents[1] / "conf"
ROOT = CONF.parent


def config(tmp_path: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=[f"run_dir={tmp_path}", *overrides])


def options() -> list[tuple[str, str]]:
    return [
        (group.name, option.stem)
        for group in sorted(CONF.iterdir())
        if group.is_dir()
        for option in sorted(group.glob("*.yaml"))
    ]


@pytest.mark.parametrize("overrides", [(), ("experiment=paper",)])
def test_default_config_is_the_papers_setup(tmp_path, overrides):
    cfg = config(tmp_path, *overrides)
    assert list(cfg.plant.num) == [0.05] and list(cfg.plant.den) == [1, -0.86, 0, 0]
    assert (cfg.setpoint.low, cfg.setpoint.high, cfg.setpoint.integer) == (0, 5, True)
    assert cfg.network.hidden_size == 150 and cfg.network.cell == "lstm"
    assert (cfg.state.d_y, cfg.state.d_a) == (2, 2)
    assert list(cfg.reward.alpha) == [0.01, 0.005]
    # the default budget is 200 episodes, the paper's (experiment=paper) 300
    episodes = 300 if overrides else 200
    assert cfg.train.total_frames == episodes * cfg.env.max_steps


@pytest.mark.parametrize(("group", "option"), options())
def test_every_option_of_every_group_builds_and_learns(tmp_path, group, option):
    cfg = config(tmp_path, f"{group}={option}", "debug=smoke")
    s = setup(cfg)
    batch = next(iter(s.collector))  # one collected batch, then its updates
    s.collector.shutdown()
    progress = Progress()
    scalars = learn(s, cfg, batch, progress)
    assert progress.frames == batch.numel() > 0
    assert progress.updates == int(batch.numel() * cfg.algo.updates_per_frame) > 0
    losses = {k: v for k, v in scalars.items() if k.startswith("loss/")}
    assert "loss/critic" in losses and all(map(math.isfinite, losses.values())), scalars


def test_plant_override_builds_that_plant(tmp_path):
    s = setup(config(tmp_path, "plant.num=[0.1]", "plant.den=[1,-1.2,0.35]", "debug=smoke"))
    plant = s.evaluator.protocol_envs[0][0].base_env.plant
    assert plant.num == (0.1,) and plant.den == (1.0, -1.2, 0.35)
    assert plant.steady_state_gain == pytest.approx(0.1 / 0.15)
    s.collector.shutdown()


def test_train_runs_in_process_with_the_smoke_budget(tmp_path):
    cfg = config(tmp_path, "debug=smoke", "logger=none")
    metrics = train(cfg)
    assert metrics["frames"] == 400
    assert metrics["updates"] == 400 * cfg.algo.updates_per_frame  # from the first batch on
    for name in (METRICS_FILE, CHECKPOINT_FILE, "controller.pt", "controller_final.pt"):
        assert (tmp_path / name).is_file()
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


def test_with_prioritized_replay_each_update_hands_its_td_errors_back(tmp_path):
    cfg = config(tmp_path, "debug=smoke", "algo.priority_alpha=1.0")
    s = setup(cfg)
    assert isinstance(s.buffer.sampler, PrioritizedSampler)
    batch = next(iter(s.collector))
    s.collector.shutdown()
    priority = s.buffer._sampler._priority
    progress = Progress()
    learn(s, cfg, batch, progress)  # stores 100 transitions, then 50 updates of 32
    assert progress.updates == 50
    stored = priority[: len(s.buffer)]
    # replayed transitions now carry |td error| (+ eps), the rest still the initial 1
    assert (stored != 1.0).sum() > 50 and stored.max() > stored.min() > 0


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
    scalars = learn(s, cfg, batch, progress)
    assert progress.updates == 50
    assert scalars["train/sigma"] == pytest.approx(scale, rel=1e-5)
    assert torch.isfinite(torch.tensor(scalars["loss/critic"]))


@pytest.mark.filterwarnings("ignore:Got conflicting batch_sizes")  # the third draw rule
def test_learning_from_one_draw_per_batch_equals_a_replay_sample_per_update(tmp_path, monkeypatch):
    cfg = config(tmp_path, "debug=smoke")

    def learned(draws) -> dict[str, torch.Tensor]:
        monkeypatch.setattr("procrl.train.update_samples", draws)
        torch.manual_seed(0)
        s = setup(cfg)
        batch = next(iter(s.collector))
        s.collector.shutdown()
        learn(s, cfg, batch, Progress())  # 50 updates
        return {k: v.clone() for k, v in s.objective.loss.state_dict().items()}

    together = learned(update_samples)
    separate = learned(lambda buffer, count: (buffer.sample() for _ in range(count)))
    assert together.keys() == separate.keys()
    for key, value in together.items():  # actor, critic and their targets, exactly
        assert torch.equal(value, separate[key]), key
    changed = learned(
        lambda buffer, count: (buffer.sample(2 * buffer.batch_size)[::2] for _ in range(count))
    )
    assert not all(torch.equal(v, changed[k]) for k, v in together.items())  # can tell


def test_policy_average_is_the_ema_of_the_actor_weights():
    actor = torch.nn.Linear(2, 1)
    average = make_policy_average(actor, 0.9)
    for step in range(3):
        with torch.no_grad():
            actor.weight.fill_(float(step + 1))
        average.update_parameters(actor)
    # the first update copies, then avg <- 0.9 avg + 0.1 new: 1, 1.1, 1.29
    assert average.module.weight[0, 0].item() == pytest.approx(1.29)
    assert make_policy_average(actor, 0.0) is None
    for bad in (1.0, -0.1, True, "0.9"):
        with pytest.raises(ValueError, match="policy_average"):
            make_policy_average(actor, bad)


def test_fused_policy_average_matches_torchs_averaged_model_through_a_resume():
    torch.manual_seed(0)
    actor = torch.nn.LSTM(2, 8)
    actor.register_buffer("scale", torch.ones(2))
    ours = make_policy_average(actor, 0.95)
    theirs = AveragedModel(actor, multi_avg_fn=get_ema_multi_avg_fn(0.95))
    for step in range(6):
        with torch.no_grad():
            for p in actor.parameters():
                p.add_(torch.randn_like(p))
            actor.scale.fill_(step)
        ours.update_parameters(actor)
        theirs.update_parameters(actor)
        if step == 2:  # a resume: a fresh average loaded from the checkpoint's state
            state = ours.state_dict()
            ours = make_policy_average(actor, 0.95)
            ours.load_state_dict(state)
    assert ours.n_averaged.item() == theirs.n_averaged.item() == 6
    mine, reference = ours.state_dict(), theirs.state_dict()
    assert list(mine) == list(reference)
    for key, value in mine.items():
        torch.testing.assert_close(value, reference[key], rtol=1e-6, atol=1e-7)
    assert ours.module.scale[0].item() == 5.0


def test_policy_average_warmup_follows_the_early_actor_then_reaches_the_decay():
    actor = torch.nn.Linear(1, 1, bias=False)
    average = make_policy_average(actor, 0.99, warmup=True)
    assert [round(average.decay_after(n), 4) for n in (1, 10, 100, 1000)] == [
        round(2 / 11, 4),
        round(11 / 20, 4),
        round(101 / 110, 4),
        0.99,
    ]
    expected = 0.0
    for step in range(5):
        with torch.no_grad():
            actor.weight.fill_(float(step))
        if step == 0:
            expected = 0.0  # the first update copies
        else:  # after n updates: avg <- d avg + (1 - d) new, d = (1 + n) / (10 + n)
            d = (1 + step) / (10 + step)
            expected = d * expected + (1 - d) * step
        average.update_parameters(actor)
    assert average.module.weight.item() == pytest.approx(expected, rel=1e-6)
    plain = make_policy_average(actor, 0.99)
    assert plain.decay_after(1) == 0.99
    with pytest.raises(ValueError, match="policy_average_warmup"):
        make_policy_average(actor, 0.99, warmup="yes")


def test_with_a_policy_average_the_average_is_what_is_evaluated_and_saved(tmp_path):
    train(config(tmp_path, "debug=smoke", "logger=none", "algo.policy_average=0.99"))
    saved = torch.load(tmp_path / CHECKPOINT_FILE, weights_only=True)["policy_average"]
    final = Controller.load(tmp_path / "controller_final.pt").actor.state_dict()
    assert final.keys() and all(
        torch.equal(value, saved[f"module.{name}"]) for name, value in final.items()
    )
    actor = torch.load(tmp_path / CHECKPOINT_FILE, weights_only=True)["loss"]
    weight = "actor_network_params.module.head.weight"
    assert not torch.equal(actor[weight], saved["module.head.weight"])  # not the raw actor


def test_controller_returns_exactly_what_the_trained_actor_returns(tmp_path):
    train(config(tmp_path, "debug=smoke", "logger=none"))
    ctrl = Controller.load(tmp_path)
    env = make_eval_env(ctrl_plant(), [3.0], d_y=ctrl.d_y, d_a=ctrl.d_a)
    actor = TensorDictModule(ctrl.actor, in_keys=policy_keys(ctrl.d_a), out_keys=["action"])
    with torch.no_grad():
        rollout = env.rollout(60, actor, break_when_any_done=False)
    ctrl.reset()
    stepped = [ctrl.step(y=y, setpoint=3.0) for y in rollout["y"][0, :, 0].tolist()]
    assert stepped == rollout["action"][0, :, 0].tolist()


def ctrl_plant():
    from procrl.plant import PlantSpec

    return PlantSpec(num=[0.05], den=[1, -0.86, 0, 0], dt=1.0, u_min=-10.0, u_max=30.0)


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
        "train.figure_every_frames=200",
    )
    assert result.returncode == 0, result.stderr
    assert "Controller.load" in result.stdout and "tensorboard --logdir" in result.stdout
    events = EventAccumulator(str(tmp_path / "tensorboard")).Reload()
    tags = events.Tags()["scalars"]
    for tag in (
        "eval/return",
        "eval/iae",
        "eval/tv",
        "eval/test_return",
        "loss/critic",
        "loss/actor",
        "time/fps",
        "train/episode_return",
    ):
        assert tag in tags, tag
    # every 100 frames (each batch); the figure at the first evaluation, then at the
    # first evaluation past each multiple of 200 frames, and at the last
    assert [e.step for e in events.Scalars("eval/return")] == [100, 200, 300, 400]
    assert [e.step for e in events.Images("eval/tracking")] == [100, 200, 400]
    assert (tmp_path / CHECKPOINT_FILE).is_file()
    ctrl = Controller.load(tmp_path / "controller.pt")
    assert ctrl.spec.hidden_size == 8
    assert isinstance(ctrl.step(y=0.0, setpoint=2.0), float)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["no_such_key=1"], "no_such_key"),
        (["network.hidden_size=0"], "network.hidden_size"),
        (["algo=nope"], "algo"),
        (["plant.den=[0,1,-0.5]"], "leading zero"),
        (["reward.alpha=[0.001,0.01]"], "reward.alpha"),
        (["state.d_y=-1"], "state.d_y"),
    ],
)
def test_bad_input_ends_the_run_before_training_with_a_message(tmp_path, overrides, message):
    result = run_cli(tmp_path, "debug=smoke", *overrides, timeout=120)
    assert result.returncode != 0
    assert message in result.stderr
    assert "Traceback" not in result.stderr + result.stdout
    assert not (tmp_path / CHECKPOINT_FILE).exists()
