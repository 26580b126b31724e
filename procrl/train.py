"""``python -m procrl.train [hydra overrides]``: train a controller.

The loop is :func:`procrl.rl.train.train`; this command composes the config, resumes a
run, judges the shipped controller against the baselines
(:func:`procrl.reports.comparison.judge_run`), and returns the best validation return
for sweepers.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from procrl.cli import check_overrides
from procrl.config import ConfigError
from procrl.files import CONF_DIR, HYDRA_DIR, LOG_FILE, remove_unused_run_dir
from procrl.reports.comparison import judge_run
from procrl.rl.checkpoint import ResumeError, TrainingInterrupted, resume_config
from procrl.rl.summary import summary
from procrl.rl.train import TrainingDiverged, train

__all__ = ["cli", "main"]

INTERRUPTED = 130  # the shell's exit status for a run stopped by SIGINT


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
        metrics = train(cfg, judge=judge_run)
    except ConfigError as error:
        _remove_unused_hydra_dir(None)
        return _fail(f"invalid configuration: {error}", 2)
    except ResumeError as error:
        _remove_unused_hydra_dir(None)
        return _fail(str(error), 2)
    except TrainingDiverged as error:
        return _fail(f"training diverged: {error}", 3)
    except TrainingInterrupted as error:  # ends a sweep too: the user asked to stop
        _remove_unused_hydra_dir(None)  # a resume's own folder; the run's is kept
        print(f"procrl.train: {error}", file=sys.stderr)
        sys.exit(INTERRUPTED)
    except KeyboardInterrupt:  # a second Ctrl-C, or one outside the loop
        _remove_unused_hydra_dir(None)
        print("procrl.train: interrupted", file=sys.stderr)
        sys.exit(INTERRUPTED)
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
