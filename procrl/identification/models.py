"""The models identification fits: a first- or second-order lag with dead time, as a
continuous process sampled by zero-order hold, its dead time any real number of periods.

``G(s) = K e^{-θ s} / (τ s + 1)`` (``fopdt``) or ``K e^{-θ s} / ((τ1 s + 1)(τ2 s + 1))``
(``sopdt``). A dead time ``θ = n Δ + δ`` with ``0 <= δ < Δ`` samples exactly as the
modified z-transform has it: the input held over a period reaches the lag in two parts,
``u_{k-n-1}`` for the first ``δ`` and ``u_{k-n}`` for the rest, so the discrete model is
``z^{-n}`` times a transfer function with one extra numerator term. python-control's
``sample_system`` has no dead time, hence the few lines of matrix exponentials here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm
from scipy.signal import lfilter, ss2tf

KINDS = ("fopdt", "sopdt")
# Two lags closer than this share of the slower are sampled by matrix exponentials: their
# partial fractions cancel (to about 1e-13 of the gain at this share)
DISTINCT_LAGS = 1e-2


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
        if len(self.time_constants) == 1:  # the closed form of the same: µs, not ms
            num, den = _first_order(self.gain, self.time_constants[0], self.dt, fraction)
            return (num[:-1], den[:-1], n) if fraction == 0.0 else (num, den, n)
        slow, fast = self.time_constants
        if slow - fast > DISTINCT_LAGS * slow:
            num, den = _two_lags(self.gain, slow, fast, self.dt, fraction)
            return (num[:-1], den[:-1], n) if fraction == 0.0 else (num, den, n)
        a, b, c = _lag_state_space(self.gain, self.time_constants)
        order = a.shape[0]
        phi, gamma_late = _hold(a, b, self.dt - fraction)  # u_{k-n} over the last Δ - δ
        _, gamma_early = _hold(a, b, fraction)  # u_{k-n-1} over the first δ
        gamma_early = phi @ gamma_early  # ... carried through the rest of the period
        phi = expm(a * self.dt)
        # states [x; w] with w_k = u_{k-n-1}: x+ = Φ x + Γ_early w + Γ_late u, w+ = u
        a_d = np.block([[phi, gamma_early], [np.zeros((1, order)), np.zeros((1, 1))]])
        b_d = np.vstack([gamma_late, np.ones((1, 1))])
        c_d = np.hstack([c, np.zeros((1, 1))])
        num, den = ss2tf(a_d, b_d, c_d, np.zeros((1, 1)))
        num, den = np.asarray(num, dtype=float).ravel(), np.asarray(den, dtype=float).ravel()
        if abs(den[-1]) < 1e-14 and abs(num[-1]) < 1e-14:  # δ = 0: the extra state is idle
            num, den = num[:-1], den[:-1]
        return num, den, n

    def simulate(self, u: np.ndarray) -> np.ndarray:
        """The output's deviation for the input's deviation ``u`` from rest [y unit]."""
        num, den, n = self.discrete()
        shifted = np.concatenate([np.zeros(n), u[: u.size - n]]) if n else u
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
    """``K / ((τ1 s + 1)(τ2 s + 1))`` as the sum of its partial fractions
    ``K τi / (τ1 - τ2) / (τi s + 1)`` (signed), each sampled in closed form: the same
    model as the matrix exponentials, without them (a fit evaluates it thousands of times)."""
    (b1, b2), p = _held(gain * slow / (slow - fast), slow, dt, fraction)
    (c1, c2), q = _held(-gain * fast / (slow - fast), fast, dt, fraction)
    # (b1 z + b2) / (z (z + p)) + (c1 z + c2) / (z (z + q)), p and q the negated poles
    num = np.array([0.0, b1 + c1, b2 + c2 + b1 * q + c1 * p, b2 * q + c2 * p])
    return num, np.array([1.0, p + q, p * q, 0.0])


def _held(gain: float, tau: float, dt: float, fraction: float):
    """``((b1, b2), -pole)`` of :func:`_first_order`, ``1 - late`` and ``late - pole``
    through ``expm1``: their digits survive where ``Δ ≪ τ`` (the partial fractions'
    sum cancels the leading ones)."""
    late = math.exp(-(dt - fraction) / tau)
    b1 = -gain * math.expm1(-(dt - fraction) / tau)
    return (b1, -gain * late * math.expm1(-fraction / tau)), -math.exp(-dt / tau)


def _lag_state_space(gain: float, time_constants: tuple[float, ...]):
    """``A, B, C`` of ``K / Π (τ_i s + 1)``: the lags in series."""
    taus = np.asarray(time_constants, dtype=float)
    order = taus.size
    a = np.diag(-1.0 / taus)
    for i in range(1, order):  # lag i is driven by lag i-1's state
        a[i, i - 1] = 1.0 / taus[i]
    b = np.zeros((order, 1))
    b[0, 0] = gain / taus[0]
    c = np.zeros((1, order))
    c[0, -1] = 1.0
    return a, b, c


def _hold(a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``(e^{A h}, ∫_0^h e^{A s} ds B)``: one matrix exponential of the augmented matrix."""
    order = a.shape[0]
    augmented = np.zeros((order + 1, order + 1))
    augmented[:order, :order], augmented[:order, order:] = a * h, b * h
    exponential = expm(augmented)
    return exponential[:order, :order], exponential[:order, order:]
