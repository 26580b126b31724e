"""Where the runtime's files live: its packaged hydra configs (the loop's, the plant
server's, the certificate command's and the security options) and the folder hydra
keeps of a command, and the removal of a run folder a command left empty."""

from __future__ import annotations

import shutil
from pathlib import Path

# The hydra configs ship inside the package (package data), so an installed runtime
# finds them from any working directory.
CONF_DIR = Path(__file__).resolve().parent / "conf"
HYDRA_DIR = ".hydra"  # hydra's record of a command (config.yaml, overrides.yaml)


def remove_unused_run_dir(folder: Path, hydra_files: set[str]) -> None:
    """Remove a run folder that holds only ``hydra_files`` (hydra's own: a command that
    ended before its work began), and its parent when that leaves it empty
    (``outputs/<date>/`` of a run that was its only one). A folder holding anything
    else is left as it is."""
    if folder.is_dir() and {p.name for p in folder.iterdir()} <= hydra_files:
        shutil.rmtree(folder, ignore_errors=True)
        parent = folder.parent
        if parent.is_dir() and not any(parent.iterdir()):
            parent.rmdir()
