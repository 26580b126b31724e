"""Train a controller: ``python -m procrl.train [hydra overrides]``.

``train(cfg)`` runs collector → replay buffer → loss on what ``procrl.pipeline`` builds
and returns the run's metrics; ``main`` is the hydra entry point and returns the best
validation return for sweepers.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException
from tensordict import TensorDictBase
from tqdm import tqdm

import procrl
from procrl.agents import noise_module, noise_sigma
from procrl.checkpoint import (
    Progress,
    ResumeError,
    load_checkpoint,
    load_networks,
    read_progress,
    resume_config,
    save_checkpoint,
)
from procrl.cli import check_overrides
from procrl.comparison import RL, compare_run
from procrl.controller import Controller
from procrl.data import transitions
from procrl.files import (
    BEST_FILE,
    CHECKPOINT_FILE,
    COMPARISON_DIR,
    CONF_DIR,
    CONFIG_FILE,
    FINAL_FILE,
    HYDRA_DIR,
    LOG_FILE,
    METRICS_FILE,
    REPORT_TABLE_FILE,
    TENSORBOARD_DIR,
    remove_unused_run_dir,
    write_text_atomic,
)
from procrl.logs import RunLogger
from procrl.pi import tune_pi
from procrl.pipeline import ConfigError, Setup, make_plant, setup
from procrl.protocol import tuning_setpoints
from procrl.settings import Settings

log = logging.getLogger("procrl.train")  # not __name__: "__main__" under python -m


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
    # The actor loss has no gradient on the critic (procrl.losses.Objective): one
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


def learn(s: Setup, batch: TensorDictBase, progress: Progress) -> dict[str, float]:
    """Store a collected batch, anneal the noise, and run the updates it pays for."""
    algo = s.settings.algo
    progress.frames += batch.numel()
    done = batch["next", "done"]
    if done.any():
        progress.episode_return = batch["next", "episode_reward"][done].mean().item()
    s.buffer.extend(transitions(batch, s.d_a, algo.reward_scale))
    noise = noise_module(s.policy)
    noise.step(batch.numel())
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

    ``figure``: also log the tracking figure (rendering it into TensorBoard costs ~0.3 s,
    the rollouts ~0.3 s; hence ``train.figure_every_frames``)."""
    report = s.evaluator.run(s.greedy_policy, logger, progress.frames, figure=figure)
    progress.latest_validation_return = report["validation"]["return"]
    improved = progress.latest_validation_return > progress.best_validation_return
    if improved:
        progress.best_validation_return = progress.latest_validation_return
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
        progress = read_progress(run_dir)
    try:
        s = setup(cfg, settings, start_frames=progress.frames)
    except OmegaConfBaseException as error:  # a key the builders need is missing
        raise ConfigError(str(error)) from None
    if resuming:
        progress = load_checkpoint(run_dir, s.checkpoint_modules())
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


def train(cfg: DictConfig) -> dict:
    """Train on ``cfg`` into ``cfg.run_dir``; return the metrics also written to metrics.json.

    Raises :class:`ConfigError` for a config that cannot work (before any work or file),
    :class:`procrl.checkpoint.ResumeError` for a run that cannot be resumed, and
    :class:`TrainingDiverged` when a loss or a weight stops being finite.
    """
    settings = check_config(cfg)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.manual_seed(settings.seed)
    torch.set_num_threads(settings.train.num_threads)
    s, progress, logger = start(cfg, settings)
    file_log = _log_to_file(s.run_dir / LOG_FILE)
    fine_tuning = bool(cfg.get("init")) and not cfg.get("resume")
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
            metrics = _loop(cfg, s, progress, logger)
        except TrainingDiverged as error:
            log.error("training diverged: %s", error)
            raise
        log.info("%s", summary(metrics))
    finally:
        logging.getLogger("procrl").removeHandler(file_log)
        file_log.close()
    return metrics


def _loop(cfg: DictConfig, s: Setup, progress: Progress, logger: RunLogger) -> dict:
    train_settings = s.settings.train
    total, started = train_settings.total_frames, time.perf_counter()
    first_frames, report = progress.frames, {}
    bar = tqdm(
        total=total, initial=progress.frames, disable=not train_settings.progress, unit="frame"
    )
    try:
        for batch in s.collector if progress.frames < total else ():
            scalars = learn(s, batch, progress)
            elapsed = time.perf_counter() - started
            scalars["time/fps"] = (progress.frames - first_frames) / elapsed
            scalars["time/updates_per_s"] = progress.updates / elapsed
            if progress.frames >= progress.next_eval or progress.frames >= total:
                progress.next_eval += train_settings.eval_every_frames
                figure = progress.frames >= progress.next_figure or progress.frames >= total
                if figure:
                    progress.next_figure += train_settings.figure_every_frames
                report = evaluate_and_keep_best(s, progress, logger, figure=figure)
            logger.scalars(scalars, progress.frames)
            if progress.frames >= progress.next_checkpoint:
                progress.next_checkpoint += train_settings.checkpoint_every_frames
                logger.flush()  # what a resume keeps must be on disk before the checkpoint
                save_checkpoint(s.run_dir / CHECKPOINT_FILE, progress, s.checkpoint_modules())
            bar.update(batch.numel())
            bar.set_postfix(_progress_fields(scalars, progress), refresh=False)
    finally:
        bar.close()
        s.collector.shutdown()
        logger.flush()
    if not report:  # resumed a run that had already finished its frames: logged already
        report = s.evaluator.evaluate(s.greedy_policy)[0]
    save_checkpoint(s.run_dir / CHECKPOINT_FILE, progress, s.checkpoint_modules())
    s.evaluator.controller(s.shipped, progress.frames, report).save(s.run_dir / FINAL_FILE)
    metrics = finish(cfg, s, progress, report, time.perf_counter() - started)
    logger.hparams(
        OmegaConf.to_container(cfg, resolve=True),
        {f"{label}_return": metrics["best"][label]["return"] for label in ("validation", "test")},
    )
    logger.close()
    return metrics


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


def finish(cfg: DictConfig, s: Setup, progress: Progress, report: dict, wall: float) -> dict:
    """The run's figures: final and best controllers, and the baselines; metrics.json."""
    metrics = {
        "frames": progress.frames,
        "updates": progress.updates,
        "wall_time_s": wall,
        "final": report,
        "best": s.evaluator.report(Controller.load(s.run_dir / BEST_FILE)),
        "run_dir": str(s.run_dir),
        "procrl": {"version": procrl.__version__, "commit": s.commit},
    }
    if s.settings.train.baselines:
        plant = make_plant(cfg.plant)
        setpoints = cfg.setpoint
        pi = tune_pi(plant, tuning_setpoints(setpoints.get("low"), setpoints.get("high")))
        metrics["comparison"] = compare_run(
            s.run_dir / BEST_FILE, plant, pi, s.run_dir / COMPARISON_DIR
        )
    write_text_atomic(s.run_dir / METRICS_FILE, json.dumps(metrics, indent=2))
    return metrics


def summary(metrics: dict) -> str:
    """The few lines a user reads at the end of a run."""
    run_dir = Path(metrics["run_dir"])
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
            f"see {run_dir / COMPARISON_DIR / REPORT_TABLE_FILE})"
        )
    else:
        rows.append("  best vs      baselines not computed (train.baselines=false)")
    rows += [
        f"  controller   Controller.load({str(run_dir)!r})",
        f"  tensorboard  tensorboard --logdir {run_dir / TENSORBOARD_DIR}",
    ]
    return "\n".join(rows)


def _remove_unused_hydra_dir(keep: Path | None) -> None:
    """Remove hydra's output dir when procrl wrote nothing there (a rejected config, or
    a resume, which writes into the resumed run): it holds only hydra's own files."""
    if not HydraConfig.initialized():
        return
    output_dir = Path(HydraConfig.get().runtime.output_dir)
    if keep is not None and output_dir.resolve() == keep.resolve():
        return
    remove_unused_run_dir(output_dir, {HYDRA_DIR, LOG_FILE})


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def main(cfg: DictConfig) -> float:
    """Hydra entry point; returns the best validation return (what a sweeper maximises)."""
    try:
        if cfg.get("resume"):
            _note_ignored_overrides()
            cfg = resume_config(cfg.resume)
        metrics = train(cfg)
    except ConfigError as error:
        _remove_unused_hydra_dir(None)
        return _fail(f"invalid configuration: {error}", 2)
    except ResumeError as error:
        _remove_unused_hydra_dir(None)
        return _fail(str(error), 2)
    except TrainingDiverged as error:
        return _fail(f"training diverged: {error}", 3)
    _remove_unused_hydra_dir(Path(metrics["run_dir"]))
    print(summary(metrics))
    return metrics["best"]["validation"]["return"]


def _fail(message: str, code: int) -> float:
    """Report a user error: exit ``code``; in a sweep, end this job only and return nan
    (hydra's launchers run the other jobs, and the Optuna sweeper marks the trial failed)."""
    print(f"procrl.train: {message}", file=sys.stderr)
    if HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN:
        return math.nan
    sys.exit(code)


def _note_ignored_overrides() -> None:
    """A resumed run continues with its own config: say so if others were given."""
    if not HydraConfig.initialized():
        return
    ignored = [
        o for o in HydraConfig.get().overrides.task if not o.startswith(("resume=", "hydra"))
    ]
    if ignored:
        print(
            f"procrl.train: resume uses the run's own config.yaml; ignored: {' '.join(ignored)}",
            file=sys.stderr,
        )


def cli() -> None:
    """``python -m procrl.train``: procrl's own message for a mistyped key, then hydra."""
    check_overrides("procrl.train", "config", sys.argv[1:])
    main()


if __name__ == "__main__":
    cli()
