"""Set-point schedules: what each plant copy is asked to track, step by step."""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import torch


class SetpointSchedule:
    """Draws one set-point trajectory per plant copy at reset.

    Subclasses implement :meth:`sample`, which returns ``[*batch, length, n_y]``: the
    set-point of every sample ``t = 0 … length-1`` of the episode.
    """

    def sample(
        self, batch: torch.Size, length: int, n_y: int, generator: torch.Generator
    ) -> torch.Tensor:
        raise NotImplementedError

    @property
    def magnitude(self) -> float:
        """The largest ``|set-point|`` the schedule can ask for [y unit]."""
        raise NotImplementedError


class PiecewiseConstantSetpoints(SetpointSchedule):
    """Set-points drawn uniformly in ``[low, high]`` and held, with ``changes`` random jumps.

    Parameters
    ----------
    low, high : float, low <= high
        Range of the set-point [y unit].
    integer : bool
        Draw integers in ``{ceil(low), …, floor(high)}`` (the paper: 0 … 5) instead of reals.
    changes : int >= 0
        Number of set-point changes within an episode (0: one set-point per episode).
    min_hold : int >= 1
        No change happens in the first ``min_hold`` samples [samples].
    """

    def __init__(
        self,
        low: float = 0.0,
        high: float = 5.0,
        *,
        integer: bool = False,
        changes: int = 0,
        min_hold: int = 20,
    ) -> None:
        if not low <= high:
            raise ValueError(f"setpoint.low = {low} must not exceed setpoint.high = {high}")
        if integer and math.floor(high) < math.ceil(low):
            raise ValueError(f"setpoint range [{low}, {high}] holds no integer")
        if changes < 0:
            raise ValueError(f"setpoint.changes must be >= 0, got {changes}")
        if min_hold < 1:
            raise ValueError(f"setpoint.min_hold must be >= 1 [samples], got {min_hold}")
        self.low, self.high = float(low), float(high)
        self.integer, self.changes, self.min_hold = bool(integer), int(changes), int(min_hold)
        self.origin = 0.0  # the plant unit's value of this schedule's zero

    @property
    def magnitude(self) -> float:
        return max(abs(self.low), abs(self.high))

    def relative_to(self, origin: float) -> PiecewiseConstantSetpoints:
        """This schedule, given in a plant's units, in deviations from the operating
        point's output ``origin``: ``low - origin … high - origin``, integer draws the
        plant unit's integers (59, 60, …) less ``origin``."""
        shifted = copy.copy(self)
        shifted.low, shifted.high = self.low - origin, self.high - origin
        shifted.origin = self.origin + float(origin)
        return shifted

    def _values(self, shape: tuple[int, ...], generator: torch.Generator) -> torch.Tensor:
        if self.integer:
            low = math.ceil(self.low + self.origin - 1e-9)
            high = math.floor(self.high + self.origin + 1e-9)
            drawn = torch.randint(low, high + 1, shape, generator=generator).double()
            return (drawn - self.origin).float()
        return self.low + (self.high - self.low) * torch.rand(shape, generator=generator)

    def sample(
        self, batch: torch.Size, length: int, n_y: int, generator: torch.Generator
    ) -> torch.Tensor:
        values = self._values((*batch, self.changes + 1, n_y), generator)
        if self.changes == 0 or length <= self.min_hold:
            return values[..., :1, :].expand(*batch, length, n_y).clone()
        change_times = torch.randint(
            self.min_hold, length, (*batch, 1, self.changes), generator=generator
        )
        steps = torch.arange(length).reshape(length, 1)
        segment = (steps >= change_times).sum(-1, keepdim=True)  # [*batch, length, 1]
        return values.gather(-2, segment.expand(*batch, length, n_y))


class SetpointSequences(SetpointSchedule):
    """Copy ``i`` tracks the sequence ``sequences[i]``, each value held ``hold`` samples.

    A fixed, repeatable change schedule for evaluation, e.g.
    ``[[1, 4, 2, 5], [3, 0.5, 4.5, 2]]`` with ``hold=50`` over a 200-sample episode; the
    last value is held to the end. For a plant with several tracked outputs every value
    is a list with one set-point per output (``[[[0.5, 0], [0.5, 0.5]]]``); a number
    sets every output alike.

    Parameters
    ----------
    sequences : list of list of float (or of lists of float)
        One sequence of set-points per plant copy [y unit].
    hold : int >= 1
        Samples each value is held.
    """

    def __init__(self, sequences: Sequence[Sequence[object]], hold: int = 50) -> None:
        if not sequences or any(len(seq) == 0 for seq in sequences):
            raise ValueError(f"{type(self).__name__} needs at least one set-point per plant copy")
        if hold < 1:
            raise ValueError(f"setpoint hold must be >= 1 [samples], got {hold}")
        values = [[_vector(v) for v in seq] for seq in sequences]
        sizes = {len(v) for seq in values for v in seq}
        if len(sizes) != 1:
            raise ValueError(
                f"{type(self).__name__}: every set-point must hold the same number of outputs, "
                f"got sizes {sorted(sizes)}"
            )
        width = max(len(seq) for seq in values)
        padded = [seq + [seq[-1]] * (width - len(seq)) for seq in values]
        self.values = torch.tensor(padded)  # [copies, width, 1 or n_y]
        self.hold = int(hold)

    @property
    def magnitude(self) -> float:
        return float(self.values.abs().max())

    def sample(
        self, batch: torch.Size, length: int, n_y: int, generator: torch.Generator
    ) -> torch.Tensor:
        copies, _, outputs = self.values.shape
        if tuple(batch) != (copies,):
            raise ValueError(
                f"{type(self).__name__} holds {copies} set-point schedules but the env batch is "
                f"{tuple(batch)}: build the env with num_envs={copies}"
            )
        if outputs not in (1, n_y):
            raise ValueError(
                f"{type(self).__name__} holds {outputs} set-points per sample for a plant with "
                f"{n_y} tracked output(s): give one per output"
            )
        segment = (torch.arange(length) // self.hold).clamp(max=self.values.shape[1] - 1)
        return self.values[:, segment].expand(copies, length, n_y).clone()


class FixedSetpoints(SetpointSequences):
    """Copy ``i`` of the batch tracks ``values[i]`` for the whole episode (evaluation).

    Parameters
    ----------
    values : list of float (or of lists of float, one per tracked output)
        One set-point per plant copy [y unit]; the env's batch must be ``[len(values)]``.
    """

    def __init__(self, values: Sequence[object]) -> None:
        super().__init__([[v] for v in values], hold=1)


def _vector(value: object) -> list[float]:
    """A set-point as a list: one number per output, or one number for all."""
    if isinstance(value, Sequence) and not isinstance(value, str | bytes):
        return [float(v) for v in value]
    return [float(value)]


def episode_schedules(values: Sequence[object], n_y: int) -> tuple[list[list[object]], bool]:
    """Protocol set-points as one schedule per episode, and whether any schedule changes.

    With one tracked output, a number is a constant set-point and a list a schedule; with
    ``n_y > 1``, a list of ``n_y`` numbers is a constant set-point vector and a list of
    such lists a schedule.
    """

    def is_list(v: object) -> bool:
        return isinstance(v, Sequence) and not isinstance(v, str | bytes)

    def constant(v: object) -> bool:
        return not is_list(v) if n_y == 1 else is_list(v) and not any(is_list(e) for e in v)

    schedules = [[v] if constant(v) else list(v) for v in values]
    return schedules, any(len(s) > 1 for s in schedules)
