"""One logging path for a run: TensorBoard scalars, figures and hparams, stepped by frames."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from matplotlib.figure import Figure
from torch.utils.tensorboard import SummaryWriter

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
    ``purge_step`` (on resume): TensorBoard hides what an interrupted run logged from that
    step on, so the resumed history has neither duplicates nor holes. TorchRL's
    ``TensorboardLogger`` does not pass ``purge_step`` through, hence ``SummaryWriter``.
    """

    def __init__(
        self, run_dir: Path, *, enabled: bool = True, purge_step: int | None = None
    ) -> None:
        self._writer = (
            SummaryWriter(str(Path(run_dir) / TENSORBOARD_DIR), purge_step=purge_step)
            if enabled
            else None
        )

    def scalars(self, values: Mapping[str, float], step: int) -> None:
        if self._writer is not None:
            for name, value in values.items():
                self._writer.add_scalar(name, float(value), global_step=step)

    def figure(self, tag: str, figure: Figure, step: int) -> None:
        if self._writer is not None:
            self._writer.add_figure(tag, figure, global_step=step, close=False)

    def text(self, tag: str, text: str) -> None:
        if self._writer is not None:
            self._writer.add_text(tag, text)

    def hparams(self, config: Mapping, metrics: Mapping[str, float]) -> None:
        if self._writer is not None:
            self._writer.add_hparams(
                flatten(config),
                {f"hparam/{k}": float(v) for k, v in metrics.items()},
                run_name="hparams",
            )

    def flush(self) -> None:
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.flush()
            self._writer.close()
