"""One logging path for a run: TensorBoard scalars, figures and hparams, stepped by frames."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from matplotlib.figure import Figure
from torchrl.record.loggers import TensorboardLogger

TENSORBOARD_DIR = "tensorboard"


def flatten(tree: Mapping, prefix: str = "") -> dict[str, object]:
    """``{"a": {"b": 1}}`` → ``{"a.b": 1}``, lists as strings (what hparams accept)."""
    flat: dict[str, object] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        elif isinstance(value, bool | int | float | str):
            flat[name] = value
        else:
            flat[name] = str(value)
    return flat


class RunLogger:
    """Writes ``train/…``, ``eval/…``, ``loss/…``, ``time/…`` under ``<run_dir>/tensorboard``.

    With ``enabled=False`` every call is a no-op, so the training loop has one path.
    """

    def __init__(self, run_dir: Path, *, enabled: bool = True) -> None:
        self._logger = (
            TensorboardLogger(exp_name=TENSORBOARD_DIR, log_dir=str(run_dir)) if enabled else None
        )

    @property
    def directory(self) -> str | None:
        return None if self._logger is None else self._logger.experiment.log_dir

    def scalars(self, values: Mapping[str, float], step: int) -> None:
        if self._logger is not None:
            for name, value in values.items():
                self._logger.log_scalar(name, float(value), step=step)

    def figure(self, tag: str, figure: Figure, step: int) -> None:
        if self._logger is not None:
            self._logger.experiment.add_figure(tag, figure, global_step=step, close=False)

    def text(self, tag: str, text: str) -> None:
        if self._logger is not None:
            self._logger.experiment.add_text(tag, text)

    def hparams(self, config: Mapping, metrics: Mapping[str, float]) -> None:
        if self._logger is not None:
            self._logger.experiment.add_hparams(
                flatten(config),
                {f"hparam/{k}": float(v) for k, v in metrics.items()},
                run_name="hparams",
            )

    def close(self) -> None:
        if self._logger is not None:
            self._logger.experiment.flush()
            self._logger.experiment.close()
