"""Whether the internal model still matches the plant, from the loop's own signals:
:class:`DriftMonitor` compares the plant's and the model's responses to each input move
the loop makes (set-point changes), and flags a gain error beyond its tolerance.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

DRIFT_WINDOW = 20  # samples averaged for each level [samples]
DRIFT_GAIN_TOLERANCE = 0.1  # |K / K̂ - 1| below this is not drift (training families: ±5 %)
DRIFT_SIGNIFICANCE = 23.93  # χ²(1) at 1 - 1e-6: the pooled estimate's z² must exceed it
DRIFT_AGREEMENT = 10.83  # χ²(1) at 0.999: two responses agree below it
DRIFT_SETTLED = 0.1  # the model output at rest: moved under this share of its change over a window
DRIFT_NOISE_SAMPLES = 500  # the mismatch changes the robust noise estimate reads
DRIFT_MAD_TO_STD = 1.4826  # σ of a normal variable per median absolute deviation


def settling_samples(model: Any) -> int:
    """Samples a linear internal model needs to rest after its input moves: its
    longest dead time, one sample, and three of its slowest time constants."""
    a = np.atleast_2d(np.asarray(model.a, dtype=float))
    radius = float(np.max(np.abs(np.linalg.eigvals(a)))) if a.size else 0.0
    slowest = -1.0 / math.log(radius) if 0.0 < radius < 1.0 else 0.0
    return int(max(np.atleast_1d(model.horizon))) + 1 + math.ceil(3.0 * slowest)


def monitor_for(model: Any, noise_std: float | Any = 0.0) -> DriftMonitor | None:
    """The drift monitor of a controller's internal model: None for the actor alone and
    for a nonlinear model (an ODE's settling is not read from a matrix; not monitored)."""
    if model is None or hasattr(model, "rhs"):
        return None
    return DriftMonitor.for_model(model, noise_std=noise_std)


class _Ring:
    """The last ``size`` rows of ``n`` values, with their sum kept as they come (numpy:
    a deque of arrays would cost a conversion every sample)."""

    def __init__(self, size: int, n: int, *, keep_sum: bool = True) -> None:
        self.rows = np.zeros((size, n))
        self.total = np.zeros(n)
        self.size, self.count, self.next, self.keep_sum = size, 0, 0, keep_sum

    def __len__(self) -> int:
        return self.count

    def clear(self) -> None:
        self.rows[:] = 0.0
        self.total[:] = 0.0
        self.count, self.next = 0, 0

    def append(self, row: np.ndarray) -> None:
        if self.keep_sum:
            self.total += row - self.rows[self.next]
        self.rows[self.next] = row
        self.next = (self.next + 1) % self.size
        if self.count < self.size:
            self.count += 1
        if self.keep_sum and self.next == 0:  # the sum afresh once a turn: no rounding kept
            self.total = self.rows.sum(axis=0)

    @property
    def last(self) -> np.ndarray:
        return self.rows[self.next - 1]

    @property
    def first(self) -> np.ndarray:
        """The oldest row held."""
        return self.rows[self.next if self.count == self.size else 0]

    def mean_but_first(self) -> np.ndarray:
        """The mean of every row held but the oldest (of all when not yet full)."""
        if self.count < self.size:
            return self.total / max(self.count, 1)
        return (self.total - self.first) / (self.size - 1)

    def values(self) -> np.ndarray:
        return self.rows[: self.count] if self.count < self.size else self.rows


class _Response:
    """One set-point change's experiment, per output: the levels before it, and
    the estimate once the model's output has come to rest after it."""

    def __init__(self, m_before: np.ndarray, y_before: np.ndarray, start: int) -> None:
        self.m_before, self.y_before, self.start = m_before, y_before, start
        self.theta = np.full(m_before.shape, np.nan)
        self.variance = np.full(m_before.shape, np.nan)
        self.measured_at = -1


class DriftMonitor:
    """Whether the internal model still matches the plant, from the loop's own signals
    (nothing here changes the input the controller writes).

    What it tests
        The internal model's mismatch ``m_t = y_t - ŷ_t`` holds the plant's disturbances
        and noise, and, where the model is wrong, the part of the plant's response to the
        input that the model gets wrong. A constant disturbance or a load step moves ``m``
        by itself; a model error moves it **with the model's output**, every time the input
        moves it. So the monitor takes each set-point change, the loop's exogenous
        excitation, as one experiment: the mismatch's level change from rest before the
        change to rest after it, against the model output's level change over the same
        interval,

            θ_k = (m̄⁺ - m̄⁻) / (ŷ⁺ - ŷ⁻),

        each level the mean over the last ``window`` samples (``θ = K / K̂ - 1`` for a gain
        error: the plant's static gain against the model's). With white measurement noise
        of std σ, ``var θ_k = 2 σ² / (window (ŷ⁺ - ŷ⁻)²)``. A load or output step that
        falls inside one response shifts that response's ``θ_k`` by its own size; a model
        error shifts every response's by the same ``θ``. The model is flagged as drifted
        when the last two responses agree (``(θ_k - θ_{k-1})² / (v_k + v_{k-1})`` under the
        99.9 % point of χ²(1)), their pooled estimate ``θ̄`` is significant (``θ̄² / v̄``
        over the 1 - 10⁻⁶ point, :data:`DRIFT_SIGNIFICANCE`) and it matters (``|θ̄|`` over
        ``gain_tolerance``). It matches again at the first response whose own ``θ_k`` lies
        within the tolerance.

        σ is the larger of the noise the controller was trained or identified with and a
        robust estimate from the loop (the median absolute change of ``m``, over the last
        :data:`DRIFT_NOISE_SAMPLES` samples): a noisier loop than the file says widens the test
        instead of raising alarms.

    What it does not see
        A change of dead time or time constant alone leaves the static gain as it was:
        the level test does not flag it (``docs/deploy.md``). Without set-point changes
        there is no experiment and the statistic stays where it was.

    Parameters
    ----------
    n_y : int
        Tracked outputs; each is tested on its own, a set-point change of any of them
        starting an experiment for all.
    settle : int >= 1
        Samples after a set-point change before the response may be at rest
        (:func:`settling_samples` of the model).
    noise_std : float or sequence, >= 0
        The measurement noise's std the controller was trained or identified with, per
        output (0: estimated from the loop alone).
    window : int >= 2
        Samples averaged for each level.
    gain_tolerance : float > 0
        The smallest relative gain error flagged.
    """

    def __init__(
        self,
        *,
        n_y: int = 1,
        settle: int,
        noise_std: float | Any = 0.0,
        window: int = DRIFT_WINDOW,
        gain_tolerance: float = DRIFT_GAIN_TOLERANCE,
    ) -> None:
        if not (isinstance(settle, int) and settle >= 1):
            raise ValueError(f"drift monitor: settle must be a whole number >= 1, got {settle!r}")
        if not (isinstance(window, int) and window >= 2):
            raise ValueError(f"drift monitor: window must be a whole number >= 2, got {window!r}")
        if not gain_tolerance > 0:
            raise ValueError(f"drift monitor: gain_tolerance must be > 0, got {gain_tolerance!r}")
        noise = np.broadcast_to(np.asarray(noise_std, dtype=float), (n_y,)).copy()
        if not np.all(np.isfinite(noise) & (noise >= 0)):
            raise ValueError(f"drift monitor: noise_std must be >= 0, got {noise_std!r}")
        self.n_y, self.settle, self.window = n_y, settle, window
        self.noise_std, self.gain_tolerance = noise, float(gain_tolerance)
        self.reset()

    @classmethod
    def for_model(cls, model: Any, noise_std: float | Any = 0.0, **options) -> DriftMonitor:
        """The monitor of an internal model (``InternalModel``, ``MultiLoopModel``)."""
        n_y = int(np.size(model.y_model))
        return cls(n_y=n_y, settle=settling_samples(model), noise_std=noise_std, **options)

    def reset(self) -> None:
        """No history: the next sample is the first of the loop."""
        # (m_t, ŷ_t) of the last window + 1 samples, and m_t - m_{t-1} of the last 500
        self._levels_ring = _Ring(self.window + 1, 2 * self.n_y)
        self._changes = _Ring(DRIFT_NOISE_SAMPLES, self.n_y, keep_sum=False)
        self._sigma, self._sigma_at = self.noise_std, -1
        self._setpoint: np.ndarray | None = None
        self._current: _Response | None = None
        self._previous: _Response | None = None
        self._t = 0
        self.statistic = np.zeros(self.n_y)  # the pooled z² (0: no two responses yet)
        self.estimate = np.full(self.n_y, np.nan)  # the pooled θ̄, K / K̂ - 1
        self.drifted = np.zeros(self.n_y, dtype=bool)
        self.flagged = False  # any output's model flagged: drifted.any()

    def gap(self) -> None:
        """The internal model restarted (the loop resumed after samples whose inputs it
        did not follow: manual mode, a write that failed): the response under way and
        the levels are dropped; the last measured response and the flag stay. A sample
        without a trustworthy ``y`` is simply not given to :meth:`update`."""
        self._levels_ring.clear()
        self._setpoint, self._current = None, None

    def update(self, *, y, y_model, setpoint) -> bool:
        """One sample of the loop: the measured ``y_t``, the model's ``ŷ_t`` and the
        set-point ``sp_t`` (numbers, or arrays of ``n_y``). Returns whether any output's
        model is flagged as drifted after it."""
        # a few numpy calls a sample: on arrays of one or two values each costs more than
        # the arithmetic (the whole update stays within a fraction of the actor's step)
        y = np.asarray(y, dtype=float).reshape(-1)
        y_model = np.asarray(y_model, dtype=float).reshape(-1)
        setpoint = np.asarray(setpoint, dtype=float).reshape(-1)
        if not math.isfinite(float(y.sum() + y_model.sum())):
            return self.flagged  # a sample the loop did not trust
        mismatch = y - y_model
        ring = self._levels_ring
        if ring.count:
            self._changes.append(mismatch - ring.last[: self.n_y])
        if self._setpoint is not None and (setpoint != self._setpoint).any():
            self._start_response()
        self._setpoint = setpoint
        ring.append(np.concatenate((mismatch, y_model)))
        self._t += 1
        if self._current is not None:
            self._measure(self._current)
        return self.flagged

    def _model_output(self, *, last: bool) -> np.ndarray:
        """``ŷ`` of the newest sample held, or of the oldest."""
        ring = self._levels_ring
        return (ring.last if last else ring.first)[self.n_y :]

    def _levels(self) -> tuple[np.ndarray, np.ndarray]:
        """The means of ``m`` and ``ŷ`` over the last :attr:`window` samples."""
        means = self._levels_ring.mean_but_first()
        return means[: self.n_y], means[self.n_y :]

    def _start_response(self) -> None:
        if self._current is not None and np.any(np.isfinite(self._current.theta)):
            self._previous = self._current  # a response measured at rest
        resting = self._levels_ring.count >= self.window and self._at_rest(self._previous_move())
        if not resting:
            self._current = None  # the loop was still moving: no baseline
            return
        m_before, y_before = self._levels()
        self._current = _Response(m_before, y_before, self._t)

    def _previous_move(self) -> np.ndarray:
        """The model output's last move, what :meth:`_at_rest` measures rest against."""
        if self._previous is None:
            return np.zeros(self.n_y)
        return self._model_output(last=True) - self._previous.y_before

    def _at_rest(self, move: np.ndarray) -> bool:
        moving = np.abs(self._model_output(last=True) - self._model_output(last=False))
        return bool(np.all(moving <= DRIFT_SETTLED * np.abs(move) + 4 * self._level_std()))

    def _noise(self) -> np.ndarray:
        """σ per output: the given one, or the loop's own where that is larger (read
        again every 100 samples: a median is too dear for every sample)."""
        if len(self._changes) < 2 * self.window:
            return self.noise_std
        if self._t - self._sigma_at >= DRIFT_NOISE_SAMPLES // 5:
            changes = self._changes.values()
            spread = np.median(np.abs(changes - np.median(changes, axis=0)), axis=0)
            self._sigma = np.maximum(self.noise_std, DRIFT_MAD_TO_STD * spread / math.sqrt(2.0))
            self._sigma_at = self._t
        return self._sigma

    def _level_std(self) -> np.ndarray:
        return self._noise() * math.sqrt(2.0 / self.window)

    def _measure(self, response: _Response) -> None:
        if self._t - response.start < max(self.settle, self.window):
            return
        if self._t - response.measured_at < self.window:
            return  # measured at rest: read again once the levels have moved on a window
        m_after, y_after = self._levels()
        move = y_after - response.y_before
        level_std = self._level_std()
        at_rest = (
            np.abs(self._model_output(last=True) - self._model_output(last=False))
            <= DRIFT_SETTLED * np.abs(move) + 4 * level_std
        )
        # a move within the levels' noise tells nothing about the gain
        informative = at_rest & (np.abs(move) > 10 * level_std) & (np.abs(move) > 0)
        if not informative.any():
            return
        safe = np.where(informative, move, 1.0)
        # an output still settling, or moved by a disturbance, keeps its last estimate
        theta = np.where(informative, (m_after - response.m_before) / safe, response.theta)
        variance = np.where(informative, 2 * level_std**2 / safe**2 + 1e-300, response.variance)
        response.theta, response.variance = theta, variance
        response.measured_at = self._t
        self._judge(theta, variance)

    def _judge(self, theta: np.ndarray, variance: np.ndarray) -> None:
        known = np.isfinite(theta)
        matches = known & (np.abs(theta) < self.gain_tolerance)
        self.drifted = self.drifted & ~matches
        self.flagged = bool(self.drifted.any())
        if self._previous is None:
            return
        before, v_before = self._previous.theta, self._previous.variance
        pair = known & np.isfinite(before)
        with np.errstate(invalid="ignore", divide="ignore"):
            agree = (theta - before) ** 2 / (variance + v_before) < DRIFT_AGREEMENT
            pooled_v = 1.0 / (1.0 / variance + 1.0 / v_before)
            pooled = pooled_v * (theta / variance + before / v_before)
            z2 = pooled**2 / pooled_v
        self.statistic = np.where(pair & agree, z2, 0.0)
        self.estimate = np.where(pair & agree, pooled, np.nan)
        flagged = pair & agree & (z2 > DRIFT_SIGNIFICANCE) & (np.abs(pooled) > self.gain_tolerance)
        self.drifted = self.drifted | flagged
        self.flagged = bool(self.drifted.any())
