"""Train a controller: ``python -m procrl.train [hydra overrides]``.

``train(cfg)`` wires the builders and runs collector → replay buffer → loss; ``main``
is the hydra entry point and returns the best validation return for sweepers.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import hydra
import torch
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch.optim.swa_utils import AveragedModel
from tqdm import tqdm

from procrl.agents import dims_from_env, make_actor, make_critic, noise_module, noise_sigma
from procrl.baselines import tune_pi
from procrl.checkpoint import (
    CHECKPOINT_FILE,
    CONFIG_FILE,
    METRICS_FILE,
    Progress,
    load_checkpoint,
    read_progress,
    resume_config,
    save_checkpoint,
)
from procrl.comparison import RL, compare_run, tuning_setpoints
from procrl.controller import BEST_FILE, FINAL_FILE, Controller
from procrl.data import (
    PrioritizedSampler,
    make_collector,
    make_multistep,
    make_replay_buffer,
    transitions,
    update_samples,
)
from procrl.envs import make_env
from procrl.evaluation import Evaluator
from procrl.files import CONF_DIR, write_text_atomic
from procrl.logs import RunLogger
from procrl.losses import Objective, Optimizers, make_optimizers
from procrl.transforms import policy_keys
from procrl.validation import validate, warn_unreachable_setpoints


class ConfigError(ValueError):
    """A configuration value that cannot work; raised before any training starts."""


def _build(node: DictConfig, *args):
    """``hydra.utils.instantiate`` that reports the builder's own ``ValueError`` message."""
    try:
        return (
            instantiate(node, _convert_="all")(*args)
            if args
            else instantiate(node, _convert_="all")
        )
    except InstantiationException as error:
        cause = error.__cause__
        raise ConfigError(str(cause) if cause is not None else str(error)) from None


@dataclass
class Setup:
    """Everything the training loop needs, built from the config."""

    run_dir: Path
    objective: Objective
    optimizers: Optimizers
    collector: object
    buffer: object
    policy: object
    actor: torch.nn.Module
    evaluator: Evaluator
    d_a: int
    multistep: object = None  # n-step returns applied to each batch before storing
    average: PolicyAverage | None = None  # EMA of the actor: what is evaluated and shipped

    @property
    def shipped(self) -> torch.nn.Module:
        """The network evaluated, kept as the controller and saved: the actor, or its
        exponential moving average when ``algo.policy_average > 0``."""
        return self.average.module if self.average is not None else self.actor

    @property
    def greedy_policy(self) -> TensorDictModuleBase:
        if self.average is None:
            return self.policy  # its noise is off under the evaluator's deterministic mode
        return TensorDictModule(
            self.average.module, in_keys=policy_keys(self.d_a), out_keys=["action"]
        )


def setup(cfg: DictConfig, start_frames: int = 0) -> Setup:
    """Validate the config and build env, networks, loss, collector and buffer from it.

    ``start_frames``: frames already done (on resume); the collector runs the rest.
    """
    try:
        validate(cfg)
        plant = _build(cfg.plant)
        setpoints = _build(cfg.setpoint)
        if hasattr(setpoints, "low"):
            warn_unreachable_setpoints(plant, setpoints.low, setpoints.high)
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
            # a finished run resumed has no frames left; its collector is never iterated
            total_frames=max(cfg.train.total_frames - start_frames, cfg.algo.frames_per_batch),
            init_random_frames=max(cfg.algo.init_random_frames - start_frames, 0),
        )
        buffer = make_replay_buffer(
            size=cfg.algo.buffer_size,
            batch_size=cfg.algo.batch_size,
            priority_alpha=cfg.algo.get("priority_alpha", 0.0),
            priority_beta=cfg.algo.get("priority_beta", 0.4),
        )
        multistep = make_multistep(cfg.algo.get("n_steps", 1), cfg.algo.loss.gamma)
        average = make_policy_average(
            actor.module,
            cfg.algo.get("policy_average", 0.0),
            cfg.algo.get("policy_average_warmup", False),
        )
        evaluator = Evaluator(plant, **noise, spec=spec, dims=dims, dt=plant.period)
        optimizers = make_optimizers(
            objective,
            lr_actor=cfg.algo.lr_actor,
            lr_critic=cfg.algo.lr_critic,
            total_updates=int(cfg.train.total_frames * cfg.algo.updates_per_frame),
            final_lr_fraction=cfg.algo.final_lr_fraction,
        )
    except ValueError as error:
        raise ConfigError(str(error)) from None
    return Setup(
        run_dir=Path(cfg.run_dir),
        objective=objective,
        optimizers=optimizers,
        collector=collector,
        buffer=buffer,
        multistep=multistep,
        average=average,
        policy=policy,
        actor=actor.module,
        evaluator=evaluator,
        d_a=cfg.state.d_a,
    )


def make_policy_average(
    actor: torch.nn.Module, decay: float, warmup: bool = False
) -> PolicyAverage | None:
    """An exponential moving average of the actor's weights, updated after each actor step
    (torch's ``AveragedModel``); ``decay`` 0 means none. DDPG's greedy policy moves a lot
    from one evaluation to the next (public-test return ±2 between evaluations 1000 frames
    apart); averaging the weights over the last ~``1 / (1 - decay)`` updates smooths that.
    With ``warmup`` the decay after ``n`` updates is ``min(decay, (1 + n) / (10 + n))``, so
    the early average does not drag the first, poor actors along."""
    if isinstance(decay, bool) or not isinstance(decay, int | float) or not 0 <= decay < 1:
        raise ValueError(f"algo.policy_average must be a number in [0, 1), got {decay!r}")
    if not isinstance(warmup, bool):
        raise ValueError(f"algo.policy_average_warmup must be true or false, got {warmup!r}")
    if decay == 0:
        return None
    return PolicyAverage(actor, decay, warmup)


class PolicyAverage(AveragedModel):
    """torch's ``AveragedModel`` (same state dict: the averaged module and ``n_averaged``)
    as an EMA whose update is one ``torch._foreach_lerp_`` over tensor lists collected
    once, with, optionally, the decay warm-up of TensorFlow's ``ExponentialMovingAverage``.

    ``AveragedModel.update_parameters`` rebuilds its tensor lists, groups them by device
    and checks its counter at every call: 0.146 ms against this one's 0.039 ms for the
    LSTM-150 actor, timed alone on 5000 calls (about 1 % of a ~10 ms update).
    """

    def __init__(self, actor: torch.nn.Module, decay: float, warmup: bool = False) -> None:
        super().__init__(actor)
        self.decay = decay
        self.warmup = warmup
        self.__dict__["_source"] = None  # the model the lists below belong to (no submodule)
        self._param_lists: tuple[list, list] = ([], [])  # (averaged, source) parameters
        self._buffer_lists: tuple[list, list] = ([], [])  # (averaged, source) buffers

    def decay_after(self, updates: int) -> float:
        """The decay applied at the update that follows ``updates`` averaged ones."""
        return min(self.decay, (1 + updates) / (10 + updates)) if self.warmup else self.decay

    def update_parameters(self, model: torch.nn.Module) -> None:
        if model is not self._source:
            self.__dict__["_source"] = model
            self._param_lists = (
                [p.detach() for p in self.module.parameters()],
                [p.detach() for p in model.parameters()],
            )
            self._buffer_lists = (
                [b.detach() for b in self.module.buffers()],
                [b.detach() for b in model.buffers()],
            )
        updates = int(self.n_averaged)
        if updates == 0:  # the first update copies, as AveragedModel's does
            torch._foreach_copy_(*self._param_lists)
        else:
            torch._foreach_lerp_(*self._param_lists, 1 - self.decay_after(updates))
        if self._buffer_lists[0]:  # as AveragedModel without use_buffers: kept in sync
            torch._foreach_copy_(*self._buffer_lists)
        self.n_averaged += 1


def update(s: Setup, grad_clip: float, index: int, sample: TensorDictBase) -> dict[str, float]:
    """One gradient step of the critic, and of the actor and targets every ``policy_delay``,
    on a replay ``sample`` (``procrl.data.update_samples``)."""
    objective = s.objective
    losses = objective.loss(sample)
    if isinstance(s.buffer.sampler, PrioritizedSampler):  # hand the TD errors back
        s.buffer.update_priority(sample["index"], sample[objective.loss.tensor_keys.priority])
    update_actor = index % objective.policy_delay == 0
    optim = s.optimizers
    optim.critic.zero_grad(set_to_none=True)
    optim.actor.zero_grad(set_to_none=True)
    # Both backward passes before any step: the actor loss reads the critic's weights,
    # which an optimizer step would modify in place. The actor's gradient stops at its
    # own parameters (DirectDDPGLoss's actor loss runs through the live critic).
    losses[objective.critic_loss_key].backward()
    if update_actor:
        losses[objective.actor_loss_key].backward(inputs=objective.actor_parameters())
    torch.nn.utils.clip_grad_norm_(objective.critic_parameters(), grad_clip)
    optim.critic.step()
    out = {"loss/critic": losses[objective.critic_loss_key].item()}
    if update_actor:
        torch.nn.utils.clip_grad_norm_(objective.actor_parameters(), grad_clip)
        optim.actor.step()
        objective.target_updater.step()
        if s.average is not None:
            s.average.update_parameters(s.actor)
        out["loss/actor"] = losses[objective.actor_loss_key].item()
    optim.step_schedules()
    return out


class TrainingDiverged(RuntimeError):
    """A loss or a parameter stopped being finite; the last good files are kept."""


def check_finite(s: Setup, progress: Progress, losses: dict[str, float]) -> None:
    """Stop at the first non-finite loss or parameter, naming the update and frame."""
    bad = [name for name, value in losses.items() if not math.isfinite(value)]
    if not bad:
        parameters = [*s.objective.actor_parameters(), *s.objective.critic_parameters()]
        if not all(torch.isfinite(p).all() for p in parameters):
            bad = ["a network parameter"]
    if bad:
        raise TrainingDiverged(
            f"{', '.join(bad)} became non-finite at update {progress.updates} (frame "
            f"{progress.frames}); the last good checkpoint ({CHECKPOINT_FILE}) and controller "
            f"({BEST_FILE}) in {s.run_dir} are kept. Lower algo.lr_critic/algo.lr_actor or "
            "algo.reward_scale, or check the plant's scaling"
        )


def checkpoint_modules(s: Setup) -> dict[str, object]:
    """Everything a checkpoint saves and a resume restores, by name."""
    return {
        "loss": s.objective.loss,
        "optim_actor": s.optimizers.actor,
        "optim_critic": s.optimizers.critic,
        "schedule_actor": s.optimizers.schedules[0],
        "schedule_critic": s.optimizers.schedules[1],
        "exploration": noise_module(s.policy),
        **({"policy_average": s.average} if s.average is not None else {}),
    }


def learn(s: Setup, cfg: DictConfig, batch, progress: Progress) -> dict[str, float]:
    """Store a collected batch, anneal the noise, and run the updates it pays for."""
    progress.frames += batch.numel()
    done = batch["next", "done"]
    if done.any():  # read before n-step returns shift the "next" entries
        progress.episode_return = batch["next", "episode_reward"][done].mean().item()
    stored = s.multistep(batch) if s.multistep is not None else batch
    s.buffer.extend(transitions(stored, s.d_a, cfg.algo.reward_scale))
    noise = noise_module(s.policy)
    noise.step(batch.numel())
    scalars = {"train/episode_return": progress.episode_return, "train/sigma": noise_sigma(noise)}
    # A fresh buffer (also after a resume) first holds init_random_frames transitions.
    if len(s.buffer) >= max(cfg.algo.init_random_frames, cfg.algo.batch_size):
        progress.update_credit += batch.numel() * cfg.algo.updates_per_frame
        for sample in update_samples(s.buffer, int(progress.update_credit)):
            losses = update(s, cfg.algo.grad_clip, progress.updates, sample)
            progress.updates += 1
            if not all(math.isfinite(v) for v in losses.values()):
                check_finite(s, progress, losses)
            scalars.update(losses)
        progress.update_credit -= int(progress.update_credit)
        check_finite(s, progress, {})
    return scalars


def evaluate_and_keep_best(
    s: Setup, progress: Progress, logger: RunLogger, *, figure: bool = True
) -> dict:
    """Greedy evaluation; the controller file is replaced when validation improves.

    ``figure``: also log the tracking figure (rendering it into TensorBoard costs ~0.3 s,
    the rollouts ~0.3 s; hence ``train.figure_every_frames``)."""
    report = s.evaluator.run(s.greedy_policy, logger, progress.frames, figure=figure)
    progress.latest_validation_return = report["validation"]["return"]
    if progress.latest_validation_return > progress.best_validation_return:
        progress.best_validation_return = progress.latest_validation_return
        s.evaluator.controller(s.shipped, progress.frames, report).save(s.run_dir / BEST_FILE)
    return report


def start(cfg: DictConfig) -> tuple[Setup, Progress, RunLogger]:
    """Build the run, fresh or (``cfg.resume``) from its last checkpoint."""
    run_dir = Path(cfg.run_dir)
    resuming = bool(cfg.get("resume"))
    progress = Progress(next_checkpoint=cfg.train.checkpoint_every_frames)
    if resuming:  # the counters first: the collector is sized by what is left
        progress = read_progress(run_dir)
    s = setup(cfg, start_frames=progress.frames)
    if resuming:
        progress = load_checkpoint(run_dir, checkpoint_modules(s))
    s.run_dir.mkdir(parents=True, exist_ok=True)
    logger = RunLogger(
        s.run_dir,
        enabled=cfg.logger.tensorboard,
        purge_step=progress.frames + 1 if resuming else None,
    )
    if not resuming:
        config_text = OmegaConf.to_yaml(cfg, resolve=True)
        write_text_atomic(s.run_dir / CONFIG_FILE, config_text)  # what resume/evaluate read
        logger.text("config", f"```\n{config_text}\n```")
    return s, progress, logger


def train(cfg: DictConfig) -> dict:
    """Train on ``cfg`` into ``cfg.run_dir``; return the metrics also written to metrics.json."""
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    try:
        validate(cfg)  # before anything else reads the config
    except ValueError as error:
        raise ConfigError(str(error)) from None
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.train.num_threads)
    s, progress, logger = start(cfg)
    total, started = cfg.train.total_frames, time.perf_counter()
    first_frames, report = progress.frames, {}
    bar = tqdm(total=total, initial=progress.frames, disable=not cfg.train.progress, unit="frame")
    try:
        for batch in s.collector if progress.frames < total else ():
            scalars = learn(s, cfg, batch, progress)
            elapsed = time.perf_counter() - started
            scalars["time/fps"] = (progress.frames - first_frames) / elapsed
            scalars["time/updates_per_s"] = progress.updates / elapsed
            if progress.frames >= progress.next_eval or progress.frames >= total:
                progress.next_eval += cfg.train.eval_every_frames
                figure = progress.frames >= progress.next_figure or progress.frames >= total
                if figure:
                    progress.next_figure += cfg.train.figure_every_frames
                report = evaluate_and_keep_best(s, progress, logger, figure=figure)
            logger.scalars(scalars, progress.frames)
            if progress.frames >= progress.next_checkpoint:
                progress.next_checkpoint += cfg.train.checkpoint_every_frames
                logger.flush()  # what a resume keeps must be on disk before the checkpoint
                save_checkpoint(s.run_dir / CHECKPOINT_FILE, progress, checkpoint_modules(s))
            bar.update(batch.numel())
            bar.set_postfix(
                episode_return=f"{progress.episode_return:.1f}",
                eval_return=f"{progress.latest_validation_return:.2f}",
            )
    finally:
        bar.close()
        s.collector.shutdown()
        logger.flush()
    if not report:  # resumed a run that had already finished its frames: logged already
        report = s.evaluator.evaluate(s.greedy_policy)[0]
    save_checkpoint(s.run_dir / CHECKPOINT_FILE, progress, checkpoint_modules(s))
    s.evaluator.controller(s.shipped, progress.frames, report).save(s.run_dir / FINAL_FILE)
    metrics = finish(cfg, s, progress, report, time.perf_counter() - started)
    logger.hparams(
        OmegaConf.to_container(cfg, resolve=True),
        {f"{label}_return": metrics["best"][label]["return"] for label in ("validation", "test")},
    )
    logger.close()
    return metrics


def finish(cfg: DictConfig, s: Setup, progress: Progress, report: dict, wall: float) -> dict:
    """The run's figures: final and best controllers, and the baselines; metrics.json."""
    metrics = {
        "frames": progress.frames,
        "updates": progress.updates,
        "wall_time_s": wall,
        "final": report,
        "best": s.evaluator.report(Controller.load(s.run_dir / BEST_FILE)),
        "run_dir": str(s.run_dir),
    }
    if cfg.train.baselines:
        plant = _build(cfg.plant)
        pi = tune_pi(plant, tuning_setpoints(cfg))
        metrics["comparison"] = compare_run(
            s.run_dir / BEST_FILE, plant, pi, s.run_dir / "comparison"
        )
    write_text_atomic(s.run_dir / METRICS_FILE, json.dumps(metrics, indent=2))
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
    if "comparison" in metrics:
        gaps = metrics["comparison"]
        rows.append(
            f"  best vs      optimum {gaps['gap_to_optimum_pct'][RL]:+.1f} %, "
            f"tuned PI {gaps['gap_to_pi_pct'][RL]:+.1f} % (return; + is worse, "
            f"see {Path(run_dir) / 'comparison' / 'table.md'})"
        )
    rows += [
        f"  controller   Controller.load({run_dir!r})",
        f"  tensorboard  tensorboard --logdir {Path(run_dir) / 'tensorboard'}",
    ]
    return "\n".join(rows)


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def main(cfg: DictConfig) -> float:
    """Hydra entry point; returns the best validation return (what a sweeper maximises)."""
    try:
        if cfg.get("resume"):
            cfg = resume_config(cfg.resume)
        metrics = train(cfg)
    except (ConfigError, OmegaConfBaseException) as error:
        print(f"procrl.train: invalid configuration: {error}", file=sys.stderr)
        sys.exit(2)
    except ValueError as error:  # a resume that cannot be done
        print(f"procrl.train: {error}", file=sys.stderr)
        sys.exit(2)
    except TrainingDiverged as error:
        print(f"procrl.train: training diverged: {error}", file=sys.stderr)
        sys.exit(3)
    print(summary(metrics))
    return metrics["best"]["validation"]["return"]


if __name__ == "__main__":
    main()
