"""Atomic file writes: a temporary file beside the target, then a rename."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import torch

# The hydra configs live beside the package (the design card's top level); an editable
# install (pip install -e .) keeps them there.
CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


def _atomic(path: str | Path, write: Callable[[BinaryIO], None]) -> None:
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


def save_atomic(obj: object, path: str | Path) -> None:
    """``torch.save`` that never leaves a torn file, even if the process is killed."""
    _atomic(path, lambda stream: torch.save(obj, stream))


def write_text_atomic(path: str | Path, text: str) -> None:
    """``Path.write_text`` that never leaves a torn file."""
    _atomic(path, lambda stream: stream.write(text.encode()))
