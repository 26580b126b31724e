"""Where procrl's files live: its packaged configs, the layout of a run directory, and
atomic writes (a temporary file beside the target, then a rename).

Every name of a file that procrl writes into, or reads from, a run directory is
defined here and imported everywhere else.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

# the folder hydra keeps of a command, and the removal of a run folder a command left
# empty: the runtime's, which its commands share with procrl's
from procrl_runtime.files import HYDRA_DIR as HYDRA_DIR
from procrl_runtime.files import remove_unused_run_dir as remove_unused_run_dir

# The hydra configs ship inside the package (package data), so an installed procrl
# finds them from any working directory.
CONF_DIR = Path(__file__).resolve().parent / "conf"

# A run directory (hydra's run dir, or run_dir=…), as procrl.train writes it.
CONFIG_FILE = "config.yaml"  # the resolved training config: read by resume and evaluate
METRICS_FILE = "metrics.json"  # the run's final figures: read by procrl.report
CHECKPOINT_FILE = "checkpoint.pt"  # networks, optimisers, counters: read by resume
BEST_FILE = "controller.pt"  # the shipped controller (best validation return)
FINAL_FILE = "controller_final.pt"  # the controller after the last update
LOG_FILE = "train.log"  # procrl.train's log of the run
TENSORBOARD_DIR = "tensorboard"
COMPARISON_DIR = "comparison"  # the shipped controller against the PI and the optimum
EVALUATION_DIR = "evaluation"  # procrl.evaluate's reports, one folder per call (evaluate.yaml)
# What a comparison folder holds (procrl.reports.comparison.write_report).
REPORT_METRICS_FILE = "metrics.json"
REPORT_TABLE_FILE = "table.md"
REPORT_FIGURE_FILE = "tracking.png"
ROBUSTNESS_STEM = "robustness"  # robustness.json, .md and .png of protocol=robustness


def write_atomic(path: str | Path, write: Callable[[BinaryIO], None]) -> None:
    """Write ``path`` through ``write(stream)`` so that it never is a torn file, even if
    the process is killed: a temporary file beside it, then a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(temporary, 0o644)  # mkstemp creates 0600; run outputs are shared files
        os.replace(temporary, path)  # atomic on POSIX: readers see the old or the new file
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | Path, text: str) -> None:
    """``Path.write_text`` that never leaves a torn file."""
    write_atomic(path, lambda stream: stream.write(text.encode()))


def source_commit() -> str:
    """The git commit of this procrl's source, ``-dirty`` with uncommitted changes
    ("commit unknown" outside a checkout): the provenance written with a run's figures."""
    if not (CONF_DIR.parents[1] / ".git").exists():  # an installed copy, not a checkout
        return "commit unknown"
    try:
        found = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--abbrev=7"],
            cwd=CONF_DIR.parent,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return "commit unknown"
    described = found.stdout.strip()
    return f"commit {described}" if found.returncode == 0 and described else "commit unknown"
