"""The process model: a SISO transfer function with its sampling and actuator limits,
checked on creation (:class:`PlantSpec`), and its drifted copies."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import control
import numpy as np

STATE_LIMIT = 1e6  # bound on |x| of an unstable plant (allow_unstable=true)


def coefficients(name: str, value: object) -> tuple[float, ...]:
    """Read a list of polynomial coefficients, refusing MIMO or malformed input early."""
    expected = "a non-empty list of numbers in descending powers (e.g. [1, -0.86, 0, 0])"
    if isinstance(value, str | bytes) or not isinstance(value, Sequence):
        raise ValueError(f"plant.{name} must be {expected}, got {value!r}")
    if any(isinstance(v, Sequence) and not isinstance(v, str) for v in value):
        raise ValueError(
            f"plant.{name} = {list(value)!r} looks like a MIMO system (nested lists); "
            "a transfer-function matrix is a plant of its own kind "
            "(_target_: procrl.plant.mimo.TransferMatrix, as in plant=woodberry); "
            "this SISO plant takes one list of coefficients"
        )
    try:
        coeffs = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"plant.{name} must be {expected}, got {value!r}") from None
    if not coeffs or not all(math.isfinite(c) for c in coeffs):
        raise ValueError(f"plant.{name} must be {expected} of finite numbers, got {value!r}")
    return coeffs


def numbers_per(
    name: str, value: object, n: int, what: str, *, positive: bool = False
) -> tuple[float, ...]:
    """One finite number per input, output or state of a plant (a single number applies
    to all), refused naming ``plant.<name>`` and how many it needs."""
    single = isinstance(value, int | float) and not isinstance(value, bool)
    values = [value] * n if single else value
    if isinstance(values, str | bytes) or not isinstance(values, Sequence) or len(values) != n:
        raise ValueError(f"plant.{name} must hold one number per {what} ({n}), got {value!r}")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"plant.{name} must hold finite numbers, got {value!r}")
        if positive and v <= 0:
            raise ValueError(f"plant.{name} must hold numbers > 0, got {value!r}")
    return tuple(float(v) for v in values)


def check_sampling(dt: object, sample_time: object) -> None:
    """``dt`` for a transfer function in ``z``, or ``sample_time`` for one in ``s``."""
    for name, value in (("dt", dt), ("sample_time", sample_time)):
        if value is not None and not (isinstance(value, int | float) and value > 0):
            raise ValueError(f"plant.{name} must be a positive number or null, got {value!r}")
    if dt is None and sample_time is None:
        raise ValueError(
            "plant.dt and plant.sample_time are both null: give dt for a discrete "
            "transfer function in z, or sample_time to discretise a continuous one in s"
        )
    if dt is not None and sample_time is not None:
        raise ValueError(
            f"plant.sample_time = {sample_time} samples a continuous plant, but "
            f"plant.dt = {dt} makes this one discrete (num and den in z): set "
            "plant.dt=null for a transfer function in s, or drop plant.sample_time"
        )


def _check_drift(gain: float, time_constant: float, delay: int) -> None:
    """Refuse the factors of :meth:`PlantSpec.perturbed` that describe no plant."""
    if not (isinstance(gain, int | float) and math.isfinite(gain) and gain > 0):
        raise ValueError(f"a plant's gain factor must be a number > 0, got {gain!r}")
    if not (isinstance(time_constant, int | float) and time_constant > 0):
        raise ValueError(f"a time-constant factor must be a number > 0, got {time_constant!r}")
    if isinstance(delay, bool) or not isinstance(delay, int):
        raise ValueError(f"a dead-time change must be an integer [samples], got {delay!r}")


def _with_dead_time(num: np.ndarray, den: np.ndarray, delay: int) -> np.ndarray:
    """``den`` with ``delay`` samples of dead time added (trailing zeros) or removed."""
    if delay > 0:
        return np.concatenate([den, np.zeros(delay)])
    if delay < 0:
        pure = len(den) - len(np.trim_zeros(np.round(den, 15), "b"))
        if pure < -delay or len(num) > len(den) + delay:
            raise ValueError(
                f"cannot remove {-delay} sample(s) of dead time: the plant has {pure} "
                "pure delay(s) beyond its relative degree"
            )
        return den[:delay]
    return den


@dataclass(frozen=True)
class PlantSpec:
    """A SISO transfer function with its sampling and actuator limits, checked on creation.

    Parameters
    ----------
    num, den : list of float
        Numerator and denominator coefficients in descending powers of ``z`` (``dt``
        given) or of ``s`` (``dt`` null, then discretised by zero-order hold at
        ``sample_time``), as ``control.tf(num, den, dt)`` takes them.
    dt : float > 0 or None
        Sampling period of a discrete transfer function [time unit].
    sample_time : float > 0 or None
        Sampling period used to discretise a continuous one (``dt`` null) [time unit].
    delay : int >= 0
        Extra input delay [samples], appended as ``z**-delay``.
    u_min, u_max : float, u_min < u_max
        Actuator limits [input unit]; every applied input is clipped to them.
    allow_unstable : bool
        Accept poles outside the unit circle (with a warning); the simulated state is
        then bounded (``STATE_LIMIT``) so that training cannot overflow.

    Examples
    --------
    >>> spec = PlantSpec(num=[0.05], den=[1, -0.86, 0, 0], dt=1.0, u_min=-10, u_max=30)
    >>> round(spec.steady_state_gain, 3)
    0.357
    """

    num: Sequence[float]
    den: Sequence[float]
    dt: float | None = 1.0
    sample_time: float | None = None
    delay: int = 0
    u_min: float = -10.0
    u_max: float = 30.0
    allow_unstable: bool = False
    _system: control.TransferFunction = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        num = coefficients("num", self.num)
        den = coefficients("den", self.den)
        if den[0] == 0.0:
            raise ValueError(
                f"plant.den = {list(den)} has a leading zero: the first coefficient is the "
                "highest power and must be non-zero (drop the leading zeros)"
            )
        num_trimmed = np.trim_zeros(np.asarray(num), "f")
        if num_trimmed.size == 0:
            raise ValueError(f"plant.num = {list(num)} is all zeros: the plant has no gain")
        if num_trimmed.size > len(den):
            raise ValueError(
                f"plant.num = {list(num)} has a higher degree than plant.den = {list(den)}: "
                "the transfer function is improper; pad den with trailing zeros for a "
                "pure delay (e.g. den=[1, -0.86, 0, 0] for z^-3)"
            )
        check_sampling(self.dt, self.sample_time)
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or self.delay < 0:
            raise ValueError(f"plant.delay must be an integer >= 0 [samples], got {self.delay!r}")
        for name in ("u_min", "u_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"plant.{name} must be a number, got {value!r}")
        if not self.u_min < self.u_max:
            raise ValueError(f"plant.u_min = {self.u_min} must be below plant.u_max = {self.u_max}")
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)
        object.__setattr__(self, "u_min", float(self.u_min))
        object.__setattr__(self, "u_max", float(self.u_max))
        object.__setattr__(self, "_system", self._discretise(num, den))
        if not isinstance(self.allow_unstable, bool):
            raise ValueError(
                f"plant.allow_unstable must be true or false, got {self.allow_unstable!r}"
            )
        radius = self.spectral_radius
        if radius > 1.0 + 1e-9:
            if not self.allow_unstable:
                raise ValueError(
                    f"the plant is unstable (a pole of modulus {radius:.4g} lies outside the unit "
                    "circle): check plant.den, or train on it anyway with "
                    "plant.allow_unstable=true structure=none (its state is then bounded; the "
                    "internal-model structure needs a stable plant)"
                )
            # stacklevel 3: past the dataclass's generated __init__ to whoever built the plant
            warnings.warn(
                f"training on an unstable plant (pole modulus {radius:.4g}); its state is "
                f"clipped to ±{STATE_LIMIT:g} so outputs stay finite",
                stacklevel=3,
            )

    def _discretise(self, num: tuple[float, ...], den: tuple[float, ...]):
        if self.dt is None:
            system = control.sample_system(control.tf(num, den), self.sample_time, method="zoh")
        else:
            system = control.tf(num, den, self.dt)
        if self.delay:
            system = system * control.tf([1.0], [1.0] + [0.0] * self.delay, system.dt)
        return system

    @property
    def system(self) -> control.TransferFunction:
        """The discrete transfer function, delay included, in powers of ``z``."""
        return self._system

    @property
    def period(self) -> float:
        """Sampling period of the discrete plant [time unit]."""
        return float(self._system.dt)

    @property
    def steady_state_gain(self) -> float:
        """DC gain ``G(1)`` [output unit / input unit]; inf for an integrating plant."""
        return float(np.real(control.dcgain(self._system)))

    @property
    def is_stable(self) -> bool:
        """Whether every pole lies strictly inside the unit circle."""
        return self.spectral_radius < 1.0

    @property
    def spectral_radius(self) -> float:
        """The largest pole modulus (1 for an integrating plant)."""
        poles = self._system.poles()
        return float(np.max(np.abs(poles))) if poles.size else 0.0

    def perturbed(
        self, *, gain: float = 1.0, time_constant: float = 1.0, delay: int = 0
    ) -> PlantSpec:
        """This plant as a drifting process would change it, as a discrete plant in ``z``.

        Parameters
        ----------
        gain : float > 0
            Factor on the static gain.
        time_constant : float > 0
            Factor on every pole's time constant at the same static gain: a pole ``p``
            moves to ``p ** (1 / time_constant)``, where the continuous poles' ``s ->
            s / time_constant`` takes it (zero poles, the pure delays, and the zeros stay).
        delay : int
            Samples of dead time added (negative: removed; the plant must have that many
            pure delays).

        Examples
        --------
        >>> paper = PlantSpec(num=[0.05], den=[1, -0.86, 0, 0], dt=1.0)
        >>> slower = paper.perturbed(time_constant=1.3)
        >>> round(slower.steady_state_gain, 3), round(-slower.den[1], 4)
        (0.357, 0.8905)
        """
        _check_drift(gain, time_constant, delay)
        num_z, den_z = (np.asarray(c, dtype=float).ravel() for c in control.tfdata(self._system))
        num_z = np.trim_zeros(num_z, "f")
        roots = np.roots(den_z)
        moving = np.abs(roots) > 1e-12
        negative = moving & (np.abs(roots.imag) < 1e-12) & (roots.real < 0)
        if time_constant != 1 and negative.any():
            raise ValueError(
                f"a pole at {roots[negative][0].real:.4g} (negative real: it alternates "
                "every sample) has no time constant to scale; keep time_constant=1"
            )
        roots = roots.astype(complex)
        roots[moving] = roots[moving] ** (1.0 / time_constant)
        den_new = np.real(np.poly(roots)) * den_z[0]
        at_one_old, at_one_new = np.polyval(den_z, 1.0), np.polyval(den_new, 1.0)
        scale = at_one_new / at_one_old if abs(at_one_old) > 1e-12 else 1.0
        num_new = num_z * scale * gain
        den_new = _with_dead_time(num_new, den_new, delay)
        return PlantSpec(
            num=[float(c) for c in num_new],
            den=[float(c) for c in den_new],
            dt=self.period,
            u_min=self.u_min,
            u_max=self.u_max,
            allow_unstable=self.allow_unstable,
        )

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``A, B, C, D`` of a realisation of :attr:`system`, converted once."""
        ss = control.tf2ss(self._system)
        return tuple(
            np.atleast_2d(np.asarray(m, dtype=np.float64)) for m in (ss.A, ss.B, ss.C, ss.D)
        )
