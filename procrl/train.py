"""Train a controller: ``python -m procrl.train [hydra overrides]``.

``train(cfg)`` wires the builders and runs collector → replay buffer → loss; ``main``
is the hydra entry point and returns the best validation return for sweepers.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import hydra
import torch
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from procrl.agents import dims_from_env, make_actor, make_critic, noise_module
from procrl.controller import BEST_FILE, FINAL_FILE, Controller, save_atomic
from procrl.data import make_collector, make_replay_buffer, transitions
from procrl.envs import TEST_SETPOINTS, VALIDATION_SETPOINTS, make_env, make_eval_env
from procrl.evaluation import Evaluator
from procrl.logs import RunLogger
from procrl.losses import Objective

CHECKPOINT_FILE = "checkpoint.pt"
METRICS_FILE = "metrics.json"


class ConfigError(ValueError):
    """A configuration value that cannot work; raised before any training starts."""


def _build(node: DictConfig, *args):
    """``hydra.utils.instantiate`` that reports the builder's own ``ValueError`` message."""
    try:
        return instantiate(node, _convert_="all")(*args) if args else instantiate(
            node, _convert_="all"
        )
    except InstantiationException as error:
        cause = error.__cause__
        raise ConfigError(str(cause) if cause is not None else str(error)) from None


@dataclass
class Setup:
    """Everything the training loop needs, built from the config."""

    run_dir: Path
    objective: Objective
    optim_actor: torch.optim.Optimizer
    optim_critic: torch.optim.Optimizer
    collector: object
    buffer: object
    policy: object
    actor: torch.nn.Module
    evaluator: Evaluator
    d_a: int


def setup(cfg: DictConfig) -> Setup:
    """Validate the config and build env, networks, loss, collector and buffer from it."""
    try:
        plant = _build(cfg.plant)
        setpoints = _build(cfg.setpoint)
        spec = _build(cfg.network)
        windows = dict(d_y=cfg.state.d_y, d_a=cfg.state.d_a)
        noise = dict(
            noise_std=cfg.env.noise_std,
            disturbance_size=cfg.env.disturbance_size,
            disturbance_time=cfg.env.disturbance_time,
        )
        env = make_env(
            plant,
            setpoints,
            num_envs=cfg.env.num_envs,
            alpha=list(cfg.reward.alpha),
            max_steps=cfg.env.max_steps,
            seed=cfg.seed,
            **windows,
            **noise,
        )
        dims = dims_from_env(env, y_scale=max(setpoints.magnitude, 1.0))
        actor, critic = make_actor(spec, dims, env), make_critic(spec, dims)
        policy = _build(cfg.exploration, actor, env)
        objective = _build(cfg.algo.loss, actor, critic, env.action_spec_unbatched)
        collector = make_collector(
            env,
            policy,
            frames_per_batch=cfg.algo.frames_per_batch,
            total_frames=cfg.train.total_frames,
            init_random_frames=cfg.algo.init_random_frames,
        )
        buffer = make_replay_buffer(size=cfg.algo.buffer_size, batch_size=cfg.algo.batch_size)
        evaluator = Evaluator(
            validation=make_eval_env(plant, VALIDATION_SETPOINTS, **windows, **noise),
            test=make_eval_env(plant, TEST_SETPOINTS, **windows, **noise),
            spec=spec,
            dims=dims,
            dt=plant.period,
        )
        for name in ("lr_actor", "lr_critic"):
            if not cfg.algo[name] > 0:
                raise ValueError(f"algo.{name} must be > 0, got {cfg.algo[name]}")
        if not cfg.algo.updates_per_frame >= 0:
            raise ValueError(f"algo.updates_per_frame must be >= 0, got {cfg.algo.updates_per_frame}")
    except ValueError as error:
        raise ConfigError(str(error)) from None
    return Setup(
        run_dir=Path(cfg.run_dir),
        objective=objective,
        optim_actor=torch.optim.Adam(objective.actor_parameters(), lr=cfg.algo.lr_actor),
        optim_critic=torch.optim.Adam(objective.critic_parameters(), lr=cfg.algo.lr_critic),
        collector=collector,
        buffer=buffer,
        policy=policy,
        actor=actor.module,
        evaluator=evaluator,
        d_a=cfg.state.d_a,
    )


def update(s: Setup, grad_clip: float, index: int) -> dict[str, float]:
    """One gradient step of the critic, and of the actor and targets every ``policy_delay``."""
    objective = s.objective
    losses = objective.loss(s.buffer.sample())
    update_actor = index % objective.policy_delay == 0
    s.optim_critic.zero_grad(set_to_none=True)
    s.optim_actor.zero_grad(set_to_none=True)
    # Both backward passes before any step: the actor loss reads (detached views of) the
    # critic's weights, which an optimizer step would modify in place.
    losses[objective.critic_loss_key].backward()
    if update_actor:
        losses[objective.actor_loss_key].backward()
    torch.nn.utils.clip_grad_norm_(objective.critic_parameters(), grad_clip)
    s.optim_critic.step()
    out = {"loss/critic": losses[objective.critic_loss_key].item()}
    if update_actor:
        torch.nn.utils.clip_grad_norm_(objective.actor_parameters(), grad_clip)
        s.optim_actor.step()
        objective.target_updater.step()
        out["loss/actor"] = losses[objective.actor_loss_key].item()
    return out


def save_checkpoint(s: Setup, frames: int, updates: int, best: float) -> None:
    save_atomic(
        {
            "frames": frames,
            "updates": updates,
            "best_validation_return": best,
            "loss": s.objective.loss.state_dict(),
            "optim_actor": s.optim_actor.state_dict(),
            "optim_critic": s.optim_critic.state_dict(),
            "exploration": noise_module(s.policy).state_dict(),
        },
        s.run_dir / CHECKPOINT_FILE,
    )


def train(cfg: DictConfig) -> dict:
    """Train on ``cfg`` into ``cfg.run_dir``; return the metrics also written to metrics.json."""
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.train.num_threads)
    s = setup(cfg)
    s.run_dir.mkdir(parents=True, exist_ok=True)
    logger = RunLogger(s.run_dir, enabled=cfg.logger.tensorboard)
    logger.text("config", f"```\n{OmegaConf.to_yaml(cfg)}\n```")
    noise = noise_module(s.policy)
    total, started = cfg.train.total_frames, time.perf_counter()
    frames = updates = 0
    credit, next_eval, next_checkpoint = 0.0, 0, cfg.train.checkpoint_every_frames
    best, latest, episode_return = -float("inf"), float("nan"), float("nan")
    bar = tqdm(total=total, disable=not cfg.train.progress, unit="frame", dynamic_ncols=True)
    for batch in s.collector:
        frames += batch.numel()
        s.buffer.extend(transitions(batch, s.d_a, cfg.algo.reward_scale))
        noise.step(batch.numel())
        done = batch["next", "done"]
        if done.any():
            episode_return = batch["next", "episode_reward"][done].mean().item()
        scalars = {"train/episode_return": episode_return, "train/sigma": float(noise.sigma)}
        if frames >= cfg.algo.init_random_frames and len(s.buffer) >= cfg.algo.batch_size:
            credit += batch.numel() * cfg.algo.updates_per_frame
            for _ in range(int(credit)):
                scalars.update(update(s, cfg.algo.grad_clip, updates))
                updates += 1
            credit -= int(credit)
        elapsed = time.perf_counter() - started
        scalars.update({"time/fps": frames / elapsed, "time/updates_per_s": updates / elapsed})
        if frames >= next_eval or frames >= total:
            next_eval += cfg.train.eval_every_frames
            report = s.evaluator.run(s.policy, logger, frames)
            latest = report["validation"]["return"]
            if latest > best:
                best = latest
                s.evaluator.controller(s.actor, frames, report).save(s.run_dir / BEST_FILE)
        if frames >= next_checkpoint:
            next_checkpoint += cfg.train.checkpoint_every_frames
            save_checkpoint(s, frames, updates, best)
        logger.scalars(scalars, frames)
        bar.update(batch.numel())
        bar.set_postfix(episode_return=f"{episode_return:.1f}", eval_return=f"{latest:.2f}")
    bar.close()
    s.collector.shutdown()
    save_checkpoint(s, frames, updates, best)
    final = s.evaluator.run(s.policy, logger, frames, figure=False)
    s.evaluator.controller(s.actor, frames, final).save(s.run_dir / FINAL_FILE)
    best_report = s.evaluator.report(Controller.load(s.run_dir / BEST_FILE))
    metrics = {
        "frames": frames,
        "updates": updates,
        "wall_time_s": time.perf_counter() - started,
        "final": final,
        "best": best_report,
        "run_dir": str(s.run_dir),
    }
    (s.run_dir / METRICS_FILE).write_text(json.dumps(metrics, indent=2))
    logger.hparams(
        OmegaConf.to_container(cfg, resolve=True),
        {"best_validation_return": best_report["validation"]["return"],
         "best_test_return": best_report["test"]["return"]},
    )
    logger.close()
    return metrics


def summary(metrics: dict) -> str:
    """The few lines a user reads at the end of a run."""
    run_dir = metrics["run_dir"]
    rows = [
        f"procrl: trained {metrics['frames']} frames, {metrics['updates']} updates in "
        f"{metrics['wall_time_s']:.0f} s",
        f"  outputs      {run_dir}",
    ]
    for label in ("final", "best"):
        m = metrics[label]
        rows.append(
            f"  {label:<12} validation return {m['validation']['return']:.2f}, test return "
            f"{m['test']['return']:.2f} (IAE {m['test']['iae']:.2f}, TV {m['test']['tv']:.1f})"
        )
    rows += [
        f"  controller   Controller.load({run_dir!r})",
        f"  tensorboard  tensorboard --logdir {Path(run_dir) / 'tensorboard'}",
    ]
    return "\n".join(rows)


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> float:
    """Hydra entry point; returns the best validation return (what a sweeper maximises)."""
    try:
        metrics = train(cfg)
    except ConfigError as error:
        print(f"procrl.train: invalid configuration: {error}", file=sys.stderr)
        sys.exit(2)
    print(summary(metrics))
    return metrics["best"]["validation"]["return"]


if __name__ == "__main__":
    main()
