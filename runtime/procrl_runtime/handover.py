"""A new controller taken over by a running ``procrl-serve`` loop, without stopping it.

The loop re-reads its controller file (``run=``, a run folder's ``controller.onnx`` or
an ``.onnx`` file) on SIGHUP, or with ``watch=true`` when the file's modification time
changes (checked once per sample; for systems without SIGHUP). The file is loaded and
checked before anything changes: it must load (a file still being copied does not),
and control the same loop the running one does (the same signals, input bounds,
operating point and trained set-points: the settings serve checked at start hold for
it). A file that passes replaces the running controller between two samples; the
:class:`procrl_runtime.supervisor.Supervisor` restarts it from the input the plant holds
(:meth:`procrl.runtime.OnnxController.resume`), so the first new input continues from
it without a bump. A file that fails is refused, said once in ``serve.log`` and on the
console, and the running controller goes on.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from procrl_runtime.controller import OnnxController
from procrl_runtime.metadata import ONNX_FILE


class Handover:
    """When to re-read the controller file, and whether the new one fits the loop.

    Parameters
    ----------
    run : str or Path
        serve's ``run=``: a run folder (its ``controller.onnx``) or an ``.onnx`` file.
    watch : bool
        Re-read the file when its modification time changes, besides on SIGHUP.
    """

    def __init__(self, run: str | Path, *, watch: bool = False) -> None:
        path = Path(run)
        self.path = path / ONNX_FILE if path.is_dir() else path
        self.watch = watch
        self._requested = False
        self._mtime = self._modified()

    def request(self) -> None:
        """Re-read the file before the next sample (the SIGHUP handler)."""
        self._requested = True

    def due(self) -> bool:
        """Whether a re-read is asked for (SIGHUP) or the watched file changed."""
        requested, self._requested = self._requested, False
        if self.watch:
            modified = self._modified()
            if modified != self._mtime:
                self._mtime = modified
                requested = requested or modified is not None
        return requested

    def _modified(self) -> float | None:
        try:
            return self.path.stat().st_mtime
        except OSError:
            return None

    def load(self, running: OnnxController) -> OnnxController | str:
        """The controller in the file, or why it is refused (one line)."""
        try:
            new = OnnxController.load(self.path)
        # a file from disk in a running loop: whatever fails in reading it (a partial
        # copy is an onnxruntime protobuf error) is a refusal, never the loop's end
        except Exception as error:
            return f"{self.path} does not load ({type(error).__name__}: {error})"
        return mismatch(running, new) or new


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is b
    return bool(np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-9, atol=0.0))


def mismatch(running: OnnxController, new: OnnxController) -> str | None:
    """Why ``new`` cannot take over the loop ``running`` controls, or None."""
    if running.signals != new.signals:
        return f"it controls {new.signals}, the loop {running.signals}"
    for name in ("u_min", "u_max"):
        if not _same(getattr(running, name), getattr(new, name)):
            return (
                f"its {name} = {getattr(new, name)} differs from the running controller's "
                f"{getattr(running, name)}"
            )
    points = [c.operating_point.as_dict() if c.operating_point else None for c in (running, new)]
    if points[0] != points[1]:
        return f"its operating point {points[1]} differs from the running one's {points[0]}"
    if not _same(running.setpoint_range, new.setpoint_range):
        return (
            f"it was trained for set-points {new.setpoint_range}, the running one for "
            f"{running.setpoint_range}: serve it anew with its own settings"
        )
    return None
