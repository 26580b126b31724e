"""The models identification fits: a first- or second-order lag with dead time, as a
continuous process sampled by zero-order hold, its dead time any real number of periods.

``G(s) = K e^{-θ s} / (τ s + 1)`` (``fopdt``) or ``K e^{-θ s} / ((τ1 s + 1)(τ2 s + 1))``
(``sopdt``). A dead time ``θ = n Δ + δ`` with ``0 <= δ < Δ`` samples exactly as the
modified z-transform has it: the input held over a period reaches the lag in two parts,
``u_{k-n-1}`` for the first ``δ`` and ``u_{k-n}`` for the rest, so the discrete model is
``z^{-n}`` times a transfer function with one extra numerator term. python-control's
``sample_system`` has no dead time, hence the few closed forms here (a fit evaluates
them thousands of times: microseconds each, where matrix exponentials take a
millisecond).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

KINDS = ("fopdt", "sopdt")


@dataclass(frozen=True)
class LagModel:
    """A lag with dead time, in the units of the record.

    Parameters
    ----------
    gain : float
        Static gain ``K`` [y unit / u unit].
    time_constants : tuple of float > 0
        ``(τ,)`` or ``(τ1, τ2)`` with ``τ1 >= τ2`` [time unit].
    dead_time : float >= 0
        ``θ`` [time unit].
    dt : float > 0
        Sampling period [time unit].
    """

    gain: float
    time_constants: tuple[float, ...]
    dead_time: float
    dt: float

    @property
    def kind(self) -> str:
        return KINDS[len(self.time_constants) - 1]

    @property
    def delay_samples(self) -> int:
        """``n``: whole periods of the dead time."""
        return math.floor(self.dead_time / self.dt + 1e-9)

    def discrete(self) -> tuple[np.ndarray, np.ndarray, int]:
        """``(num, den, n)``: ``G(z) = z^{-n} num(z) / den(z)``, ``num`` and ``den`` in
        descending powers of ``z`` and of equal length (``num[0] = 0``: strictly proper)."""
        n = self.delay_samples
        fraction = min(max(self.dead_time - n * self.dt, 0.0), self.dt)
        if len(self.time_constants) == 1:
            num, den = _first_order(self.gain, self.time_constants[0], self.dt, fraction)
            return (num[:-1], den[:-1], n) if fraction == 0.0 else (num, den, n)
        num, den = _two_lags(self.gain, *self.time_constants, self.dt, fraction)
        return (num[:-1], den[:-1], n) if fraction == 0.0 else (num, den, n)

    def simulate(self, u: np.ndarray) -> np.ndarray:
        """The output's deviation for the input's deviation ``u`` from rest [y unit]."""
        num, den, n = self.discrete()
        # a record shorter than the dead time: the input never arrives
        shifted = np.concatenate([np.zeros(min(n, u.size)), u[: max(u.size - n, 0)]]) if n else u
        return lfilter(num, den, shifted)

    def describe(self) -> str:
        """The model as an engineer writes it."""
        lags = " ".join(f"({tau:.4g} s + 1)" for tau in self.time_constants)
        return f"G(s) = {self.gain:.4g} e^(-{self.dead_time:.4g} s) / {lags}"


def _first_order(gain: float, tau: float, dt: float, fraction: float):
    """``K / (τ s + 1)`` held over a period whose input arrives ``fraction`` late:
    ``(num, den)`` in descending powers of ``z``, of length 3."""
    pole = math.exp(-dt / tau)
    late = math.exp(-(dt - fraction) / tau)
    num = np.array([0.0, gain * (1.0 - late), gain * (late - pole)])
    return num, np.array([1.0, -pole, 0.0])


def _two_lags(gain: float, slow: float, fast: float, dt: float, fraction: float):
    """``K / ((τ1 s + 1)(τ2 s + 1))`` held over a period whose input arrives ``fraction``
    late: ``(num, den)`` of length 4, the numerator the denominator times the pulse
    response ``h_k = S(kΔ - δ) - S((k-1)Δ - δ)`` (``S`` the step response), which it
    cuts off after three terms."""
    p, q = math.exp(-dt / slow), math.exp(-dt / fast)
    (r1, h1), (r2, _), (r3, _) = (_step(k * dt - fraction, slow, fast) for k in (1, 2, 3))
    h = [gain * h1, gain * (r1 - r2), gain * (r2 - r3)]
    num = [0.0, h[0], h[1] - (p + q) * h[0], h[2] - (p + q) * h[1] + p * q * h[0]]
    return np.array(num), np.array([1.0, -(p + q), p * q, 0.0])


def _step(t: float, slow: float, fast: float) -> tuple[float, float]:
    """``(1 - S(t), S(t))`` of ``1 / ((τ1 s + 1)(τ2 s + 1))`` at ``t > 0``, each to full
    precision for equal, close and far lags: ``1 - S = e^{-s} (1 + s φ(x))`` with
    ``s = t / τ2``, ``x = t / τ2 - t / τ1`` and ``φ(x) = (e^x - 1) / x`` (the partial
    fractions' divided difference without their cancellation)."""
    s, x = t / fast, t / fast - t / slow
    if x > 1.0:  # far apart: the partial fractions lose nothing
        rest = (slow * math.exp(-t / slow) - fast * math.exp(-s)) / (slow - fast)
        return rest, 1.0 - rest
    phi = math.expm1(x) / x if x > 0.0 else 1.0
    return math.exp(-s) * (1.0 + s * phi), -math.expm1(-s) - s * math.exp(-s) * phi
