"""A record cut into segments by its gaps, and a model's output over them.

The first segment starts at rest at the record's operating point ``(u0, y0)``: ``u0`` is
its first input, ``y0`` the fitted bias. Nothing is known of the process across a gap,
so each later segment starts at rest at a level ``Y`` of its own, the inputs before it
held at ``Y / K``: its output is ``Y (1 - s(t)) + G u`` (``s`` the unit step response,
``G u`` the response from zero state). ``Y`` enters linearly, so for any model it is
the least-squares value over the segment's fitted samples, in closed form: one
parameter per segment, neither the steady state of the first input (wrong after a gap
in mid-transient or with a disturbance that moved the output) nor one noisy sample.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from procrl.identification.models import LagModel
from procrl.identification.record import DataError, Record


@dataclass(frozen=True)
class Segments:
    """The input's deviation ``u - u0``, the output ``y`` and the runs ``[start, stop)``
    they split into (in order, covering every sample)."""

    u: np.ndarray
    y: np.ndarray
    runs: tuple[tuple[int, int], ...]

    @classmethod
    def of(cls, record: Record) -> Segments:
        runs = tuple((int(a), int(b)) for a, b in record.runs)
        ends = [0, *(b for _, b in runs)]
        if (
            [a for a, _ in runs] != ends[:-1]
            or ends[-1] != record.samples
            or any(b <= a for a, b in runs)
        ):
            raise DataError(
                f"data={record.source}: the record's segments {list(runs)} do not cover its "
                f"{record.samples} samples in order"
            )
        return cls(u=record.u - record.u0, y=record.y, runs=runs)

    @property
    def samples(self) -> int:
        return int(self.u.size)

    @property
    def levels(self) -> int:
        """The segments after the first: one fitted start level each."""
        return len(self.runs) - 1

    def head(self, samples: int) -> Segments:
        """The first ``samples``: the estimation part, its last segment cut short."""
        runs = tuple((a, min(b, samples)) for a, b in self.runs if a < samples)
        return Segments(u=self.u[:samples], y=self.y[:samples], runs=runs)

    def response(
        self, model: LagModel, target: np.ndarray, fitted: int | None = None
    ) -> np.ndarray:
        """The model's output over every segment, less bias and trend; each later
        segment's start level fitted to ``target`` (the output less bias and trend) over
        its samples before ``fitted`` (all of them where it starts after: a held-out
        segment's level is its own, as ``compare`` estimates an initial state)."""
        if len(self.runs) == 1:
            return model.simulate(self.u)
        (_, stop), *later = self.runs
        out = np.empty(self.samples)
        out[:stop] = model.simulate(self.u[:stop])
        rest = 1.0 - replace(model, gain=1.0).simulate(np.ones(max(b - a for a, b in later)))
        for start, stop in later:
            moved = model.simulate(self.u[start:stop])
            shape = rest[: stop - start]
            end = stop - start if fitted is None or start >= fitted else min(stop, fitted) - start
            fitted_shape = shape[:end]  # products summed: BLAS's dot is slow under load
            level = float(np.sum((target[start : start + end] - moved[:end]) * fitted_shape))
            level /= float(np.sum(fitted_shape * fitted_shape))
            out[start:stop] = moved + level * shape
        return out

    def lagged(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """ARX rows within the segments: ``(y[k-1], u[k-n-1], y[k], k)``, an input
        before a segment's start read as its first (at rest)."""
        parts = []
        for start, stop in self.runs:
            u, y = self.u[start:stop], self.y[start:stop]
            past = np.concatenate([np.full(n + 1, u[0]), u])[: u.size]
            parts.append((y[:-1], past[1:], y[1:], np.arange(start + 1, stop, dtype=float)))
        return tuple(np.concatenate(column) for column in zip(*parts, strict=True))
