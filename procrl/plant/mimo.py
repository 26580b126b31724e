"""A multivariable linear process: a transfer-function matrix with a dead time per
channel, checked on creation and realised as one state space (:class:`TransferMatrix`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import control
import numpy as np

from procrl.plant.spec import check_sampling, coefficients, numbers_per


def _matrix(name: str, value: object, shape: tuple[int, int] | None) -> list[list[object]]:
    """A nested list ``[n_y][n_u]`` of channel entries, refused with the shape it has."""
    rows_ok = isinstance(value, Sequence) and not isinstance(value, str | bytes)
    if (
        not rows_ok
        or not value
        or not all(
            isinstance(row, Sequence) and not isinstance(row, str | bytes) and row for row in value
        )
    ):
        raise ValueError(
            f"plant.{name} must be a matrix of channels, one row per output and one entry "
            f"per input (e.g. [[[12.8], [-18.9]], [[6.6], [-19.4]]]), got {value!r}"
        )
    widths = {len(row) for row in value}
    if len(widths) != 1:
        raise ValueError(f"plant.{name} has rows of different lengths {sorted(widths)}")
    found = (len(value), widths.pop())
    if shape is not None and found != shape:
        raise ValueError(
            f"plant.{name} is {found[0]}×{found[1]} (outputs × inputs) but plant.num is "
            f"{shape[0]}×{shape[1]}: give one entry per channel"
        )
    return [list(row) for row in value]


@dataclass(frozen=True)
class TransferMatrix:
    """``n_y × n_u`` transfer functions with a dead time per channel, one batched state space.

    Parameters
    ----------
    num, den : list (outputs) of lists (inputs) of coefficient lists
        Channel ``(i, j)``, from input ``j`` to output ``i``, in descending powers of
        ``s`` (``dt`` null: discretised by zero-order hold at ``sample_time``) or of
        ``z``. A zero numerator is a channel without coupling.
    delay : list of lists of int >= 0, or one int
        Dead time of each channel [samples], appended as ``z**-delay`` after sampling.
    dt, sample_time : float > 0 or None
        As :class:`procrl.plant.spec.PlantSpec`: ``dt`` for channels in ``z``,
        ``sample_time`` for channels in ``s``.
    u_min, u_max : list of float (one per input), or one number
        Actuator limits [input units]; every applied input is clipped to its own.
    y_scale, u_scale : list of float > 0, or one number
        The size of one unit of tracking error per output and of input move per input in
        the reward: ``Σ_i |e_i| / s_y,i`` and ``Δu_j / s_u,j`` (so that plants compare).
    y_names, u_names : list of str
        Labels of the outputs and inputs in figures, reports and node lists.

    Examples
    --------
    >>> wb = TransferMatrix(
    ...     num=[[[12.8], [-18.9]], [[6.6], [-19.4]]],
    ...     den=[[[16.7, 1], [21.0, 1]], [[10.9, 1], [14.4, 1]]],
    ...     delay=[[1, 3], [7, 3]], dt=None, sample_time=1.0, u_min=-1, u_max=1)
    >>> wb.n_y, wb.n_u, wb.state_space()[0].shape
    (2, 2, (18, 18))
    >>> np.round(wb.steady_state_gain, 1).tolist()
    [[12.8, -18.9], [6.6, -19.4]]
    """

    num: Sequence[Sequence[Sequence[float]]]
    den: Sequence[Sequence[Sequence[float]]]
    delay: int | Sequence[Sequence[int]] = 0
    dt: float | None = None
    sample_time: float | None = 1.0
    u_min: float | Sequence[float] = -1.0
    u_max: float | Sequence[float] = 1.0
    y_scale: float | Sequence[float] = 1.0
    u_scale: float | Sequence[float] = 1.0
    y_names: Sequence[str] | None = None
    u_names: Sequence[str] | None = None
    _channels: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        num = _matrix("num", self.num, None)
        n_y, n_u = len(num), len(num[0])
        den = _matrix("den", self.den, (n_y, n_u))
        delay = self.delay
        if isinstance(delay, int) and not isinstance(delay, bool):
            delay = [[delay] * n_u for _ in range(n_y)]
        delay = _matrix("delay", delay, (n_y, n_u))
        check_sampling(self.dt, self.sample_time)
        channels = []
        for i, j in np.ndindex(n_y, n_u):
            where = f"[{i}][{j}]"
            lag = delay[i][j]
            if isinstance(lag, bool) or not isinstance(lag, int) or lag < 0:
                raise ValueError(
                    f"plant.delay{where} must be an integer >= 0 [samples], got {lag!r}"
                )
            channels.append(self._channel(where, num[i][j], den[i][j], lag))
        object.__setattr__(self, "_channels", tuple(channels))
        self._freeze(num, den, delay, n_y, n_u)
        radius = self.spectral_radius
        if radius > 1.0 + 1e-9:
            raise ValueError(
                f"the plant is unstable (a pole of modulus {radius:.4g} lies outside the unit "
                "circle): check the channels' plant.den"
            )

    def _channel(self, where: str, num: object, den: object, delay: int):
        """One channel as a discrete transfer function, its dead time included (None: no
        coupling)."""
        num_c = coefficients(f"num{where}", num)
        den_c = coefficients(f"den{where}", den)
        if den_c[0] == 0.0:
            raise ValueError(f"plant.den{where} = {list(den_c)} has a leading zero")
        trimmed = np.trim_zeros(np.asarray(num_c), "f")
        if trimmed.size == 0:
            return None
        if trimmed.size > len(den_c):
            raise ValueError(
                f"plant.num{where} = {list(num_c)} has a higher degree than "
                f"plant.den{where} = {list(den_c)}: the channel is improper"
            )
        if self.dt is None:
            system = control.sample_system(control.tf(num_c, den_c), self.sample_time, "zoh")
        else:
            system = control.tf(num_c, den_c, self.dt)
        if delay:
            system = system * control.tf([1.0], [1.0] + [0.0] * delay, system.dt)
        return system

    def _freeze(self, num, den, delay, n_y: int, n_u: int) -> None:
        for name, value in (("u_min", self.u_min), ("u_max", self.u_max)):
            object.__setattr__(self, name, numbers_per(name, value, n_u, "input"))
        for low, high in zip(self.u_min, self.u_max, strict=True):
            if not low < high:
                raise ValueError(
                    f"plant.u_min = {list(self.u_min)} must lie below plant.u_max = "
                    f"{list(self.u_max)} for every input"
                )
        object.__setattr__(
            self, "y_scale", numbers_per("y_scale", self.y_scale, n_y, "output", positive=True)
        )
        object.__setattr__(
            self, "u_scale", numbers_per("u_scale", self.u_scale, n_u, "input", positive=True)
        )
        for name, n, prefix in (("y_names", n_y, "y"), ("u_names", n_u, "u")):
            names = getattr(self, name)
            names = [f"{prefix}{k + 1}" for k in range(n)] if names is None else list(names)
            if len(names) != n or not all(isinstance(v, str) and v for v in names):
                raise ValueError(
                    f"plant.{name} must hold one label per {prefix} ({n}), got {names!r}"
                )
            object.__setattr__(self, name, tuple(names))
        object.__setattr__(
            self, "num", tuple(tuple(tuple(float(c) for c in ch) for ch in r) for r in num)
        )
        object.__setattr__(
            self, "den", tuple(tuple(tuple(float(c) for c in ch) for ch in r) for r in den)
        )
        object.__setattr__(self, "delay", tuple(tuple(r) for r in delay))

    @property
    def n_y(self) -> int:
        return len(self.num)

    @property
    def n_u(self) -> int:
        return len(self.num[0])

    @property
    def period(self) -> float:
        """Sampling period of the discrete plant [time unit]."""
        return float(self.dt if self.dt is not None else self.sample_time)

    def channel(self, i: int, j: int) -> control.TransferFunction:
        """The discrete transfer function from input ``j`` to output ``i``, dead time
        included (zero for a channel without coupling)."""
        system = self._channels[i * self.n_u + j]
        return control.tf([0.0], [1.0], self.period) if system is None else system

    @property
    def steady_state_gain(self) -> np.ndarray:
        """The DC gain matrix ``G(1)`` ``[n_y, n_u]``."""
        gains = [
            [float(np.real(control.dcgain(self.channel(i, j)))) for j in range(self.n_u)]
            for i in range(self.n_y)
        ]
        return np.asarray(gains)

    @property
    def spectral_radius(self) -> float:
        """The largest pole modulus over the channels."""
        poles = [np.abs(ch.poles()) for ch in self._channels if ch is not None]
        return float(max((p.max() for p in poles if p.size), default=0.0))

    @property
    def is_stable(self) -> bool:
        return self.spectral_radius < 1.0

    def perturbed(
        self,
        channel: tuple[int, int],
        *,
        gain: float = 1.0,
        time_constant: float = 1.0,
        delay: int = 0,
    ) -> TransferMatrix:
        """This plant with one channel drifted (the others as they are).

        Parameters
        ----------
        channel : (int, int)
            ``(output, input)`` of the channel.
        gain : float > 0
            Factor on its static gain.
        time_constant : float > 0
            Factor on its time constants at the same static gain: a continuous channel
            ``G(s)`` becomes ``G(time_constant · s)``; a discrete one has every pole ``p``
            moved to ``p ** (1 / time_constant)`` (as
            :meth:`procrl.plant.spec.PlantSpec.perturbed`).
        delay : int
            Samples of dead time added (negative: removed, down to none).
        """
        from procrl.plant.spec import PlantSpec, _check_drift

        _check_drift(gain, time_constant, delay)
        i, j = channel
        if not (0 <= i < self.n_y and 0 <= j < self.n_u):
            raise ValueError(f"channel ({i}, {j}) is not one of the {self.n_y}×{self.n_u} plant's")
        if self._channels[i * self.n_u + j] is None:
            raise ValueError(f"channel ({i}, {j}) has no coupling: nothing drifts")
        num = [[list(c) for c in row] for row in self.num]
        den = [[list(c) for c in row] for row in self.den]
        lags = [list(row) for row in self.delay]
        if lags[i][j] + delay < 0:
            raise ValueError(
                f"cannot remove {-delay} sample(s) of dead time from channel ({i}, {j}): it "
                f"has {lags[i][j]}"
            )
        lags[i][j] += delay
        if self.dt is None:  # G(s) -> G(f s): the coefficient of s^k times f^k
            order = lambda c: [v * time_constant ** (len(c) - 1 - k) for k, v in enumerate(c)]  # noqa: E731
            num[i][j], den[i][j] = order(num[i][j]), order(den[i][j])
            num[i][j] = [gain * v for v in num[i][j]]
        else:
            drifted = PlantSpec(num=num[i][j], den=den[i][j], dt=self.dt).perturbed(
                gain=gain, time_constant=time_constant
            )
            num[i][j], den[i][j] = list(drifted.num), list(drifted.den)
        return replace(self, num=num, den=den, delay=lags)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``A, B, C, D`` of one realisation of the matrix: each channel realised on its
        own (``control.tf2ss``) and joined block-diagonally (``control.append``); input
        ``j`` drives every channel of column ``j``, output ``i`` sums the channels of row
        ``i``. Not minimal (``n_x`` is the sum of the channel orders), but exact, and
        python-control converts a MIMO transfer function only with slycot."""
        used = [(k, ch) for k, ch in enumerate(self._channels) if ch is not None]
        joined = control.append(*(control.tf2ss(ch) for _, ch in used))
        select_u = np.zeros((len(used), self.n_u))
        sum_y = np.zeros((self.n_y, len(used)))
        for row, (k, _) in enumerate(used):
            select_u[row, k % self.n_u] = 1.0
            sum_y[k // self.n_u, row] = 1.0
        a = np.asarray(joined.A, dtype=np.float64)
        b = np.asarray(joined.B, dtype=np.float64) @ select_u
        c = sum_y @ np.asarray(joined.C, dtype=np.float64)
        d = sum_y @ np.asarray(joined.D, dtype=np.float64) @ select_u
        return a, b, c, d
