"""The PIs of the loop's fallback: :class:`PIController` for one loop, velocity form
without windup, and :class:`DecentralisedPI`, one per paired output and input."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def _check_gain(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"PI gain {name} must be a finite number, got {value!r}")
    return float(value)


class PIController:
    """Discrete PI in velocity form, saturated without windup.

    ``u_t = clip(u_{t-1} + kp (e_t - e_{t-1}) + ki e_t, u_min, u_max)``, ``e = sp - y``,
    from ``u_{-1} = u_start`` and ``e_{-1} = 0`` (so ``u_0 = u_start + (kp + ki) e_0``:
    the proportional kick on the first error, as a positional PI ``kp e_t + ki Σ e``
    would give). The integrator is the clipped ``u_{t-1}`` itself, hence no windup.

    Parameters
    ----------
    kp : float
        Proportional gain [u unit / y unit]; negative for a reverse-acting process (a
        negative gain), with ``ki`` of the same sign.
    ki : float
        Integral gain per sample [u unit / (y unit · sample)].
    u_min, u_max : float, u_min < u_max
        Actuator limits [u unit].
    u_start : float
        The input at rest before the first sample [u unit]: 0 in deviations, the
        operating point's input in the plant's units.
    """

    def __init__(
        self, kp: float, ki: float, u_min: float, u_max: float, *, u_start: float = 0.0
    ) -> None:
        self.kp, self.ki = _check_gain("kp", kp), _check_gain("ki", ki)
        if self.kp * self.ki < 0:
            raise ValueError(
                f"PI gains kp = {kp} and ki = {ki} have opposite signs: both follow the "
                "sign of the process gain"
            )
        if not u_min < u_max:
            raise ValueError(f"PI u_min = {u_min} must be below u_max = {u_max}")
        self.u_min, self.u_max = float(u_min), float(u_max)
        self.u_start = float(u_start)
        self.reset()

    def __repr__(self) -> str:
        return f"PIController(kp={self.kp:.4g}, ki={self.ki:.4g})"

    def reset(self) -> None:
        """Plant at rest: ``u_{-1} = u_start``, ``e_{-1} = 0``."""
        self._u_last, self._error_last = self.u_start, 0.0

    def track(self, *, y: float, setpoint: float, u: float) -> None:
        """Record a sample where another law applied ``u``: the next :meth:`step`
        continues from that input and error, so taking over is bumpless."""
        self._u_last = min(max(float(u), self.u_min), self.u_max)
        self._error_last = float(setpoint) - float(y)

    def step(self, *, y: float, setpoint: float) -> float:
        """The input ``u_t`` [u unit] for the measured ``y_t`` and set-point ``sp_t``."""
        error = float(setpoint) - float(y)
        u = self._u_last + self.kp * (error - self._error_last) + self.ki * error
        self._u_last = min(max(u, self.u_min), self.u_max)
        self._error_last = error
        return self._u_last


class DecentralisedPI:
    """One velocity-form PI per pair ``(output i, input j)``:
    ``u_j,t = clip(u_j,t-1 + kp (e_i,t - e_i,t-1) + ki e_i,t, u_min_j, u_max_j)``, from
    the start input ``u0`` and ``e_{-1} = 0`` (as :class:`procrl.runtime.PIController`).
    An input without a pair holds ``u0``.

    Parameters
    ----------
    pairs : list of (int, int)
        ``(output, input)`` of each loop.
    kp, ki : list of float
        Gains per loop, signed like the paired channel's static gain [u unit / y unit].
    u_min, u_max, u0 : list of float
        Actuator limits and start input per input.
    """

    def __init__(
        self,
        pairs: Sequence[tuple[int, int]],
        kp: Sequence[float],
        ki: Sequence[float],
        u_min: Sequence[float],
        u_max: Sequence[float],
        u0: Sequence[float],
    ) -> None:
        self.pairs = [(int(i), int(j)) for i, j in pairs]
        self.kp, self.ki = np.asarray(kp, dtype=float), np.asarray(ki, dtype=float)
        self.u_min, self.u_max = np.asarray(u_min, float), np.asarray(u_max, float)
        self.u0 = np.asarray(u0, dtype=float)
        self.reset()

    def __repr__(self) -> str:
        loops = ", ".join(
            f"y{i + 1}-u{j + 1}: kp={kp:.4g} ki={ki:.4g}"
            for (i, j), kp, ki in zip(self.pairs, self.kp, self.ki, strict=True)
        )
        return f"DecentralisedPI({loops})"

    def as_dict(self) -> dict[str, list]:
        return {
            "pairs": [list(p) for p in self.pairs],
            "kp": self.kp.tolist(),
            "ki": self.ki.tolist(),
        }

    def reset(self) -> None:
        """Plant at rest: ``u_{-1} = u0``, ``e_{-1} = 0``."""
        self._u_last = self.u0.copy()
        self._error_last = np.zeros(len(self.pairs))

    def track(self, *, y, setpoint, u) -> None:
        """Record a sample where another law applied ``u``: the next :meth:`step`
        continues from those inputs and errors, so taking over is bumpless."""
        y_arr = np.atleast_1d(np.asarray(y, dtype=float))
        sp_arr = np.atleast_1d(np.asarray(setpoint, dtype=float))
        u_arr = np.broadcast_to(np.asarray(u, dtype=float), self.u0.shape)
        self._u_last = np.clip(u_arr, self.u_min, self.u_max)
        outputs = [i for i, _ in self.pairs]
        self._error_last = sp_arr[outputs] - y_arr[outputs]

    def step(self, *, y, setpoint):
        """The inputs ``u_t`` for the measured outputs ``y_t`` and set-points ``sp_t``
        (numbers for one output and input, arrays otherwise)."""
        y_arr = np.atleast_1d(np.asarray(y, dtype=float))
        sp_arr = np.atleast_1d(np.asarray(setpoint, dtype=float))
        outputs = [i for i, _ in self.pairs]
        inputs = [j for _, j in self.pairs]
        error = sp_arr[outputs] - y_arr[outputs]
        u = self._u_last.copy()
        u[inputs] = self._u_last[inputs] + self.kp * (error - self._error_last) + self.ki * error
        self._u_last = np.clip(u, self.u_min, self.u_max)
        self._error_last = error
        if self._u_last.size == 1 and np.ndim(y) == 0:
            return float(self._u_last[0])
        return self._u_last.copy()
