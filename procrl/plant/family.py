"""Families of plants around a nominal one: the ranges of ``plant.randomize``, and the
common-size realisation that lets a batch of different plants step together.

torch is imported where a family is drawn, not with the module: ``procrl.identify``
checks a family's ranges here and imports no torch (it starts in seconds)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import control
import numpy as np
from scipy.signal import tf2ss

if TYPE_CHECKING:
    import torch

    from procrl.plant.spec import PlantSpec


RANDOMIZED = ("gain", "time_constant", "delay")
PARAMETERS = 3  # what a copy's critic may see of its plant: log gain, log τ factor, dead time


@dataclass(frozen=True)
class PlantRandomization:
    """A family of plants around a nominal one (``plant.randomize``), drawn per plant copy
    at every reset of the training env; evaluation always runs the nominal plant.

    Parameters
    ----------
    gain : [low, high] of float > 0, or None
        Range of the factor on the static gain (uniform).
    time_constant : [low, high] of float > 0, or None
        Range of the factor on every pole's time constant at the same static gain.
    delay : [low, high] of int, or None
        Range of samples of dead time added (negative: removed), each integer alike.

    See :meth:`PlantSpec.perturbed` for what each factor does.
    """

    gain: tuple[float, float] | None = None
    time_constant: tuple[float, float] | None = None
    delay: tuple[int, int] | None = None

    @classmethod
    def from_config(cls, ranges: dict | None, plant: PlantSpec) -> PlantRandomization | None:
        """The ranges of ``plant.randomize`` (empty: None, the nominal plant), refused when
        one of them can give a plant that is unstable or improper."""
        ranges = {k: v for k, v in (ranges or {}).items() if v is not None}
        if not ranges:
            return None
        unknown = sorted(set(ranges) - set(RANDOMIZED))
        if unknown:
            raise ValueError(
                f"plant.randomize.{unknown[0]} is not a range procrl draws: give any of "
                f"{', '.join(RANDOMIZED)}"
            )
        parsed = {name: _range(name, value) for name, value in ranges.items()}
        family = cls(**parsed)
        family.check(plant)
        return family

    def corners(self) -> list[dict]:
        """The extreme plants of the family, as :meth:`PlantSpec.perturbed` arguments."""
        axes = [
            [(name, v) for v in getattr(self, name)]
            for name in RANDOMIZED
            if getattr(self, name) is not None
        ]
        return [dict(combo) for combo in itertools.product(*axes)]

    def check(self, plant: PlantSpec) -> None:
        for corner in self.corners():
            try:
                plant.perturbed(**corner)
            except ValueError as error:
                raise ValueError(
                    f"plant.randomize can draw a plant that procrl cannot simulate "
                    f"({', '.join(f'{k}={v}' for k, v in corner.items())}): {error}"
                ) from None

    def draw(self, count: int, rng: torch.Generator) -> dict[str, list]:
        """``count`` draws of each range, with ``rng``: name → one value per copy."""
        import torch

        draws = {}
        for name in ("gain", "time_constant"):
            bounds = getattr(self, name)
            if bounds is not None:
                low, high = bounds
                unit = torch.rand(count, generator=rng)
                draws[name] = (low + (high - low) * unit).tolist()
        if self.delay is not None:
            low, high = self.delay
            draws["delay"] = torch.randint(low, high + 1, (count,), generator=rng).tolist()
        return draws

    def sample(self, plant: PlantSpec, count: int, rng: torch.Generator) -> list[PlantSpec]:
        """``count`` plants of the family, drawn with ``rng``."""
        return self.plants(plant, self.draw(count, rng))

    @staticmethod
    def plants(plant: PlantSpec, draws: dict[str, list]) -> list[PlantSpec]:
        """The plants of :meth:`draw`'s values."""
        count = len(next(iter(draws.values())))
        return [plant.perturbed(**{k: v[i] for k, v in draws.items()}) for i in range(count)]

    @staticmethod
    def parameters(draws: dict[str, list]) -> torch.Tensor:
        """``[count, 3]``: each copy's log gain factor, log time-constant factor and dead
        time added (zero for a range not drawn): what an asymmetric critic sees."""
        import torch

        count = len(next(iter(draws.values())))
        columns = [
            torch.tensor(draws[name], dtype=torch.float64).log()
            if name in draws
            else torch.zeros(count, dtype=torch.float64)
            for name in ("gain", "time_constant")
        ]
        delay = draws.get("delay", [0] * count)
        columns.append(torch.tensor(delay, dtype=torch.float64))
        return torch.stack(columns, -1).float()

    @property
    def most_delay(self) -> int:
        return 0 if self.delay is None else max(self.delay[1], 0)


@dataclass(frozen=True)
class PlantCells(PlantRandomization):
    """Given plants of a family, copy ``i`` of a batch on ``cells[i]`` at every reset (the
    validation over a family's corners): a :class:`PlantRandomization` that draws nothing.

    ``cells``: :meth:`PlantSpec.perturbed` arguments, one dict per copy.
    """

    cells: tuple[dict, ...] = ()

    def corners(self) -> list[dict]:
        return [dict(cell) for cell in self.cells]

    def draw(self, count: int, rng: torch.Generator) -> dict[str, list]:
        if count != len(self.cells):
            raise ValueError(f"{len(self.cells)} plant cells cannot fill {count} copies")
        neutral = {"gain": 1.0, "time_constant": 1.0, "delay": 0}
        names = [name for name in RANDOMIZED if any(name in cell for cell in self.cells)]
        return {name: [cell.get(name, neutral[name]) for cell in self.cells] for name in names}

    @property
    def most_delay(self) -> int:
        return max([0, *(cell.get("delay", 0) for cell in self.cells)])


def _range(name: str, value: object) -> tuple:
    kind, expected = (int, "integers") if name == "delay" else (float, "numbers > 0")
    ok = isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2
    ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    if ok and kind is int:
        ok = all(float(v).is_integer() for v in value)
    if ok and kind is float:
        ok = all(v > 0 for v in value)
    if not ok or value[0] > value[1]:
        raise ValueError(
            f"plant.randomize.{name} must be [low, high] with low <= high, {expected}, "
            f"got {value!r}"
        )
    return tuple(kind(v) for v in value)


def companion(plant: PlantSpec, order: int) -> tuple[np.ndarray, ...]:
    """``A, B, C, D`` of ``plant`` in controllable canonical form with ``order`` states
    (padded with states the output never sees): every plant of a family steps in one
    batched product with the same state size.

    ``scipy.signal.tf2ss`` of the transfer function with ``order`` poles (at least one
    state); like the nominal plant's ``control.tf2ss`` without slycot, it drops the
    numerator's leading coefficients of at most ``1e-14 * |den[0]|``.
    """
    num, den = (np.asarray(c, dtype=float).ravel() for c in control.tfdata(plant.system))
    num = np.trim_zeros(num, "f")
    extra = order - (len(den) - 1)
    if extra < 0:
        raise ValueError(f"a plant of order {len(den) - 1} has no {order}-state realisation")
    # N z^k / D z^k: the same transfer function with `order` poles (k of them at 0)
    # scipy's rather than control.tf2ss, which converts through slycot's td04ad (another
    # realisation) wherever slycot is installed
    padding = np.zeros(extra)
    return tf2ss(np.concatenate([num, padding]), np.concatenate([den, padding]))
