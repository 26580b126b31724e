"""The training loop: ``train(cfg)`` runs collector → replay buffer → loss on what
:mod:`procrl.rl.pipeline` builds, evaluates and keeps the best controller, and returns the
run's metrics. ``python -m procrl.train`` (:mod:`procrl.train`) is its command.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException
from tensordict import TensorDictBase
from tqdm import tqdm

import procrl
from procrl.baselines.decentralised import pi_record
from procrl.config import ConfigError, Settings
from procrl.files import (
    BEST_FILE,
    CHECKPOINT_FILE,
    CONFIG_FILE,
    FINAL_FILE,
    LOG_FILE,
    METRICS_FILE,
    write_text_atomic,
)
from procrl.rl.agents import noise_module, noise_sigma, set_annealed
from procrl.rl.checkpoint import (
    Progress,
    TrainingInterrupted,
    load_checkpoint,
    load_networks,
    read_checkpoint,
    save_checkpoint,
    stop_on_signals,
)
from procrl.rl.controller import Controller
from procrl.rl.data import transitions
from procrl.rl.logs import RunLogger
from procrl.rl.pipeline import Setup, setup
from procrl.rl.summary import stop_record, summary

log = logging.getLogger("procrl.train")  # the command's name, as the log lines say
TORCH_THREADS = 1  # a second thread splits the small LSTM kernels for less than it costs
FIGURE_EVERY = 10  # evaluations a tracking figure (~0.3 s, as the rollouts), and the last

# (the shipped controller, its plant, the tuned PI, its run dir, the test protocol) ->
# metrics["comparison"]; a fine-tune's (init=) also gets deployed=<that run dir>
Judge = Callable[..., dict]


class TrainingDiverged(RuntimeError):
    """A loss or a parameter stopped being finite; the last good files are kept."""


def update(s: Setup, sample: TensorDictBase, update_actor: bool) -> dict[str, float]:
    """One gradient step of the critic, and of the actor, its average and the targets
    when ``update_actor``, on a replay ``sample``."""
    objective, optim = s.objective, s.optimizers
    losses = objective.loss(sample)
    critic_loss = losses[objective.critic_loss_key]
    actor_loss = losses[objective.actor_loss_key]
    optim.critic.zero_grad(set_to_none=True)
    optim.actor.zero_grad(set_to_none=True)
    # The actor loss has no gradient on the critic (procrl.rl.losses.Objective): one
    # backward pass serves both networks.
    (critic_loss + actor_loss if update_actor else critic_loss).backward()
    grad_clip = s.settings.algo.grad_clip
    torch.nn.utils.clip_grad_norm_(objective.critic_parameters(), grad_clip)
    optim.critic.step()
    out = {
        "loss/critic": critic_loss.item(),
        "loss/q_pred": losses["pred_value"].mean().item(),
        "loss/q_target": losses["target_value"].mean().item(),
    }
    if update_actor:
        torch.nn.utils.clip_grad_norm_(objective.actor_parameters(), grad_clip)
        optim.actor.step()
        objective.target_updater.step()
        if s.average is not None:
            s.average.update_parameters(s.actor)
        out["loss/actor"] = actor_loss.item()
    return out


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


def anneal(noise, progress: Progress, frames: int, budget_used: float | None) -> None:
    """Anneal the exploration ``noise`` over ``frames`` more collected frames or, under
    ``train.time_budget_s``, as far as the budget's used fraction ``budget_used`` when
    that is further along: a run the budget stops ends at the small noise, as a run
    that reaches its ``total_frames`` does."""
    target = progress.annealed_frames + frames
    if budget_used is None:
        noise.step(frames)  # TorchRL's per-frame linear decay
    else:
        target = max(target, math.floor(min(budget_used, 1.0) * noise.annealing_num_steps))
        set_annealed(noise, target)
    progress.annealed_frames = target


def learn(
    s: Setup, batch: TensorDictBase, progress: Progress, budget_used: float | None = None
) -> dict[str, float]:
    """Store a collected batch, anneal the noise, and run the updates it pays for."""
    algo = s.settings.algo
    progress.frames += batch.numel()
    done = batch["next", "done"]
    if done.any():
        progress.episode_return = batch["next", "episode_reward"][done].mean().item()
    s.buffer.extend(transitions(batch, s.d_a, s.reward_scale))
    noise = noise_module(s.policy)
    anneal(noise, progress, batch.numel(), budget_used)
    scalars = {
        "train/step_reward": batch["next", "reward"].mean().item(),
        "train/sigma": noise_sigma(noise),
    }
    if math.isfinite(progress.episode_return):
        scalars["train/episode_return"] = progress.episode_return
    # A fresh buffer (also after a resume) first holds init_random_frames transitions.
    if len(s.buffer) >= max(algo.init_random_frames, algo.batch_size):
        progress.update_credit += batch.numel() * algo.updates_per_frame
        for _ in range(int(progress.update_credit)):
            actor_step = progress.updates % s.objective.policy_delay == 0
            losses = update(s, s.buffer.sample(), actor_step)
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

    ``figure``: also log the tracking figure (:data:`FIGURE_EVERY`)."""
    report = s.evaluator.run(s.greedy_policy, logger, progress.frames, figure=figure)
    progress.latest_validation_return = report["validation"]["return"]
    improved = progress.latest_validation_return > progress.best_validation_return
    if improved:
        progress.best_validation_return = progress.latest_validation_return
        progress.best_frames = progress.frames
        s.evaluator.controller(s.shipped, progress.frames, report).save(s.run_dir / BEST_FILE)
    log.info(
        "frames %d: validation return %.3f, test return %.3f%s",
        progress.frames,
        report["validation"]["return"],
        report["test"]["return"],
        f" (new best: {BEST_FILE})" if improved else "",
    )
    return report


def start(cfg: DictConfig, settings: Settings) -> tuple[Setup, Progress, RunLogger]:
    """Build the run, fresh or (``cfg.resume``) from its last checkpoint."""
    run_dir = Path(cfg.run_dir)
    resuming = bool(cfg.get("resume"))
    progress = Progress(next_checkpoint=settings.train.checkpoint_every_frames)
    if resuming:  # the counters first: the collector is sized by what is left
        saved = read_checkpoint(run_dir)
        progress = Progress(**saved["progress"])
    try:
        s = setup(cfg, settings, start_frames=progress.frames)
    except OmegaConfBaseException as error:  # a key the builders need is missing
        raise ConfigError(str(error)) from None
    if resuming:
        progress = load_checkpoint(run_dir, s.checkpoint_modules(), saved)
    elif cfg.get("init"):  # fine-tuning: the trained networks, everything else anew
        sections = [OmegaConf.to_container(cfg[k], resolve=True) for k in ("network", "state")]
        load_networks(Path(cfg.init), s.objective.loss, *sections, dims=s.evaluator.dims)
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


def check_config(cfg: DictConfig) -> Settings:
    """The checked settings of ``cfg``; :class:`ConfigError` names the first bad field."""
    try:
        return Settings.from_config(cfg)
    except (ValueError, OmegaConfBaseException) as error:
        raise ConfigError(str(error)) from None


def train(cfg: DictConfig, judge: Judge | None = None) -> dict:
    """Train on ``cfg`` into ``cfg.run_dir``; return the metrics also written to metrics.json.

    With ``train.baselines``, ``judge`` scores the shipped controller against the
    baselines into ``metrics["comparison"]`` (``python -m procrl.train`` passes
    :func:`procrl.reports.comparison.judge_run`); without a judge there is no comparison.

    Raises :class:`ConfigError` for a config that cannot work (before any work or file),
    :class:`procrl.rl.checkpoint.ResumeError` for a run that cannot be resumed, and
    :class:`TrainingDiverged` when a loss or a weight stops being finite.
    """
    settings = check_config(cfg)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.manual_seed(settings.seed)
    torch.set_num_threads(TORCH_THREADS)
    s, progress, logger = start(cfg, settings)
    file_log = _log_to_file(s.run_dir / LOG_FILE)
    fine_tuning = bool(cfg.get("init")) and not cfg.get("resume")
    print(
        f"procrl.train: {'resuming' if cfg.get('resume') else 'training'} in {s.run_dir} "
        "(Ctrl-C stops at a checkpoint that resume= continues)",
        file=sys.stderr,
    )
    try:
        log.info(
            "%s %s: %d frames from frame %d (seed %d)%s",
            "resuming" if cfg.get("resume") else "training",
            s.run_dir,
            settings.train.total_frames,
            progress.frames,
            settings.seed,
            f", from the networks of {cfg.init}" if fine_tuning else "",
        )
        try:
            metrics = _loop(cfg, s, progress, logger, judge)
        except TrainingDiverged as error:
            log.error("training diverged: %s", error)
            raise
        except TrainingInterrupted as error:
            log.info("%s", error)  # the file's record; the command prints it once
            raise
        log.info("%s", summary(metrics))
    finally:
        logging.getLogger("procrl").removeHandler(file_log)
        file_log.close()
    return metrics


def _loop(
    cfg: DictConfig, s: Setup, progress: Progress, logger: RunLogger, judge: Judge | None
) -> dict:
    train_settings = s.settings.train
    total, started = train_settings.total_frames, time.perf_counter()
    first_frames, report, stopped_on, evaluated = progress.frames, {}, None, None
    evaluating_s = 0.0  # the loop's seconds in greedy evaluations (time/training_s leaves them out)
    bar = tqdm(
        total=total, initial=progress.frames, disable=not train_settings.progress, unit="frame"
    )
    with contextlib.ExitStack() as stack:
        received = stack.enter_context(stop_on_signals())
        stack.callback(logger.flush)
        stack.callback(s.collector.shutdown)
        stack.callback(bar.close)
        budget = train_settings.time_budget_s
        for batch in s.collector if progress.frames < total else ():
            used = None if budget is None else (time.perf_counter() - started) / budget
            scalars = learn(s, batch, progress, used)
            elapsed = time.perf_counter() - started
            scalars["time/fps"] = (progress.frames - first_frames) / elapsed
            scalars["time/updates_per_s"] = progress.updates / elapsed
            if progress.frames >= progress.next_eval or progress.frames >= total:
                progress.next_eval += train_settings.eval_every_frames
                figure = progress.frames >= progress.next_figure or progress.frames >= total
                if figure:
                    progress.next_figure += FIGURE_EVERY * train_settings.eval_every_frames
                evaluation_started = time.perf_counter()
                report = evaluate_and_keep_best(s, progress, logger, figure=figure)
                evaluating_s += time.perf_counter() - evaluation_started
                evaluated = progress.frames
            scalars["time/training_s"] = time.perf_counter() - started - evaluating_s
            logger.scalars(scalars, progress.frames)
            if progress.frames >= progress.next_checkpoint:
                progress.next_checkpoint += train_settings.checkpoint_every_frames
                logger.flush()  # what a resume keeps must be on disk before the checkpoint
                save_checkpoint(s.run_dir / CHECKPOINT_FILE, progress, s.checkpoint_modules())
            bar.update(batch.numel())
            bar.set_postfix(_progress_fields(scalars, progress), refresh=False)
            elapsed = time.perf_counter() - started
            stopped_on = early_stop(train_settings, progress, elapsed, evaluated == progress.frames)
            if stopped_on is not None:
                if evaluated != progress.frames:  # judge the actor as it is now
                    report = evaluate_and_keep_best(s, progress, logger, figure=True)
                break
            if received:
                logger.flush()
                save_checkpoint(s.run_dir / CHECKPOINT_FILE, progress, s.checkpoint_modules())
                raise TrainingInterrupted(
                    f"stopped by {received[0]} at frame {progress.frames} of {total}; "
                    f"checkpoint written: continue with python -m procrl.train "
                    f"resume={s.run_dir}"
                )
    if not report:  # resumed a run that had already finished its frames: logged already
        report = s.evaluator.evaluate(s.greedy_policy)[0]
    save_checkpoint(s.run_dir / CHECKPOINT_FILE, progress, s.checkpoint_modules())
    s.evaluator.controller(s.shipped, progress.frames, report).save(s.run_dir / FINAL_FILE)
    wall = time.perf_counter() - started
    metrics = finish(cfg, s, progress, report, wall, judge, stopped_on)
    logger.hparams(
        OmegaConf.to_container(cfg, resolve=True),
        {f"{label}_return": metrics["best"][label]["return"] for label in ("validation", "test")},
    )
    logger.close()
    return metrics


def early_stop(train_settings, progress: Progress, elapsed: float, evaluated: bool) -> str | None:
    """Why the run stops before its ``total_frames`` after this batch, or None: its
    ``train.time_budget_s`` is spent, or (just ``evaluated``) its validation return has
    not improved for ``train.plateau_frames``."""
    budget, plateau = train_settings.time_budget_s, train_settings.plateau_frames
    if budget is not None and elapsed >= budget:
        return "time_budget"
    if progress.frames >= train_settings.total_frames:
        return None  # the run ends on its frames
    if evaluated and plateau is not None and progress.frames - progress.best_frames >= plateau:
        return "plateau"
    return None


def _progress_fields(scalars: dict[str, float], progress: Progress) -> dict[str, str]:
    """What the progress bar shows: numbers from the first batch on."""
    fields = {"reward/step": f"{scalars['train/step_reward']:.3f}"}
    if math.isfinite(progress.episode_return):
        fields["episode_return"] = f"{progress.episode_return:.1f}"
    if math.isfinite(progress.latest_validation_return):
        fields["eval_return"] = f"{progress.latest_validation_return:.2f}"
    return fields


def _log_to_file(path: Path) -> logging.Handler:
    """Send procrl's log records (INFO and up) to the run's log file."""
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter("[%(asctime)s][%(levelname)s] %(message)s"))
    logger = logging.getLogger("procrl")
    logger.setLevel(logging.INFO)
    logger.addHandler(handler)
    return handler


def finish(
    cfg: DictConfig,
    s: Setup,
    progress: Progress,
    report: dict,
    wall: float,
    judge: Judge | None,
    stopped_on: str | None = None,
) -> dict:
    """The run's figures: final and best controllers, and the baselines; metrics.json
    (``stopped_on``: ``time_budget`` when ``train.time_budget_s`` ended the run,
    ``plateau`` when ``train.plateau_frames`` did)."""
    best = Controller.load(s.run_dir / BEST_FILE)
    metrics = {
        "frames": progress.frames,
        "updates": progress.updates,
        "wall_time_s": wall,
        "final": report,
        "best": {**s.evaluator.report(best), "frames": best.metadata.get("frames")},
        "run_dir": str(s.run_dir),
        "procrl": {"version": procrl.__version__, "commit": s.commit},
    }
    metrics.update(stop_record(stopped_on, s.settings.train))
    if s.settings.train.baselines and judge is not None:
        deployed = {"deployed": Path(cfg.init)} if cfg.get("init") else {}
        metrics["comparison"] = judge(
            best, s.plant, s.tuned_pi(), s.run_dir, s.evaluator.test, **deployed
        )
    if s.pi is not None:  # tuned once (warm start or comparison): what evaluations reuse
        metrics["pi"] = pi_record(s.pi)
    write_text_atomic(s.run_dir / METRICS_FILE, json.dumps(metrics, indent=2))
    return metrics
