"""The process: a linear time-invariant plant as a batched TorchRL environment."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import control
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from procrl.plant.disturbances import NO_DISTURBANCES, Disturbances
from procrl.plant.family import PlantRandomization, companion
from procrl.plant.setpoints import SetpointSchedule

STATE_LIMIT = 1e6  # bound on |x| of an unstable plant (allow_unstable=true)


def _coefficients(name: str, value: object) -> tuple[float, ...]:
    """Read a list of polynomial coefficients, refusing MIMO or malformed input early."""
    expected = "a non-empty list of numbers in descending powers (e.g. [1, -0.86, 0, 0])"
    if isinstance(value, str | bytes) or not isinstance(value, Sequence):
        raise ValueError(f"plant.{name} must be {expected}, got {value!r}")
    if any(isinstance(v, Sequence) and not isinstance(v, str) for v in value):
        raise ValueError(
            f"plant.{name} = {list(value)!r} looks like a MIMO system (nested lists); "
            "only SISO plants are supported for now: give one list of coefficients"
        )
    try:
        coeffs = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"plant.{name} must be {expected}, got {value!r}") from None
    if not coeffs or not all(math.isfinite(c) for c in coeffs):
        raise ValueError(f"plant.{name} must be {expected} of finite numbers, got {value!r}")
    return coeffs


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
        num = _coefficients("num", self.num)
        den = _coefficients("den", self.den)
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
        self._check_sampling()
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
                    "circle): check plant.den, or set plant.allow_unstable=true to train on it "
                    "anyway (its state is then bounded)"
                )
            warnings.warn(
                f"training on an unstable plant (pole modulus {radius:.4g}); its state is "
                f"clipped to ±{STATE_LIMIT:g} so outputs stay finite",
                stacklevel=2,
            )

    def _check_sampling(self) -> None:
        """``dt`` for a transfer function in ``z``, or ``sample_time`` for one in ``s``."""
        for name in ("dt", "sample_time"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, int | float) and value > 0):
                raise ValueError(f"plant.{name} must be a positive number or null, got {value!r}")
        if self.dt is None and self.sample_time is None:
            raise ValueError(
                "plant.dt and plant.sample_time are both null: give dt for a discrete "
                "transfer function in z, or sample_time to discretise a continuous one in s"
            )
        if self.dt is not None and self.sample_time is not None:
            raise ValueError(
                f"plant.sample_time = {self.sample_time} samples a continuous plant, but "
                f"plant.dt = {self.dt} makes this one discrete (num and den in z): set "
                "plant.dt=null for a transfer function in s, or drop plant.sample_time"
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


class LTIPlant(EnvBase):
    """``N`` copies of a discrete LTI plant stepped in one batched matrix product.

    Description
        A SISO transfer function (:class:`PlantSpec`) converted once to state space
        ``x_{t+1} = A x_t + B u_t``, ``y_{t+1} = C x_{t+1} + D u_t + d_{t+1}``, where ``d``
        is an optional step output disturbance. Every copy tracks its own set-point
        schedule. Shapes carry trailing ``n_y``/``n_u`` dimensions (1 and 1 for SISO).

    Observation (time convention: the tensordict of step ``t`` holds what the
    controller knows when it chooses ``u_t``)

        ============ ================== ==================================================
        key          shape              meaning
        ============ ================== ==================================================
        ``y``        ``[*B, n_y]``      measured output ``y_t`` (true output + noise) [y unit]
        ``y_true``   ``[*B, n_y]``      noise-free output ``y_t``; the reward uses it
        ``setpoint`` ``[*B, n_y]``      set-point ``sp_t`` for this step [y unit]
        ``u_last``   ``[*B, n_u]``      input applied at the previous step ``u_{t-1}``
                                        (after clipping; 0 at reset) [u unit]
        ``x``        ``[*B, n_x]``      plant state ``x_t`` of the realisation
        ``t``        ``[*B, 1]``        sample index ``t`` since reset (int64)
        ============ ================== ==================================================

    Action
        ``action`` ``[*B, n_u]``: the input ``u_t``, clipped to ``[u_min, u_max]`` before
        it is applied.

    Reward
        ``-|sp_t - y_true_{t+1}|``: the tracking part of the paper's eq. 11, taken after the
        move so that it credits the action that caused it. The input-increment penalty is
        added by :class:`procrl.plant.transforms.InputIncrementPenalty`.

    Start
        At rest: ``x_0 = 0``, ``u_{-1} = 0``; a new set-point schedule is drawn per copy.

    Episode end
        Never terminated; truncation at ``T`` steps comes from ``StepCounter``.

    Arguments
        ``plant`` (:class:`PlantSpec`), ``setpoints`` (:class:`SetpointSchedule`),
        ``horizon`` (steps of set-point schedule to draw), ``batch_size``,
        ``disturbances`` (:class:`procrl.plant.disturbances.Disturbances`: measurement
        noise, fixed and random steps on the output and the applied input; the observed
        ``u_last`` stays the actuator's), ``randomize`` (a family drawn per copy), ``seed``.
    """

    batch_locked = True

    def __init__(
        self,
        plant: PlantSpec,
        setpoints: SetpointSchedule,
        *,
        horizon: int = 200,
        batch_size: Sequence[int] = (),
        disturbances: Disturbances = NO_DISTURBANCES,
        randomize: PlantRandomization | None = None,
        seed: int | None = None,
    ) -> None:
        # horizon comes checked from procrl.config.EnvSettings or the protocol, the
        # disturbances by their own class, randomize from PlantRandomization.from_config
        super().__init__(batch_size=torch.Size(batch_size))
        self.plant = plant
        self.setpoints = setpoints
        self.horizon = horizon
        self.disturbances = disturbances
        self.random_steps = (disturbances.random_output_step, disturbances.random_input_step)
        # per copy: output step size and sample, input step size and sample
        self._steps = torch.zeros(*self.batch_size, 4)
        self.randomize = randomize
        if randomize is None:
            matrices = plant.state_space()
        else:  # one state size for the whole family: the largest order it can draw
            self._order = max(len(plant.perturbed(**c).den) - 1 for c in randomize.corners())
            matrices = companion(plant, self._order)
        a, b, c, d = (torch.as_tensor(m, dtype=torch.float32) for m in matrices)
        # Transposed once so that a batch of row vectors steps as x @ A^T + u @ B^T;
        # with a family, one matrix per copy ([*B, rows, columns]), drawn at each reset.
        batch = self.batch_size if randomize is not None else ()
        for name, m in (("_a_t", a), ("_b_t", b), ("_c_t", c), ("_d_t", d)):
            self.register_buffer(name, m.T.contiguous().expand(*batch, *m.T.shape).clone())
        self.n_x, self.n_u, self.n_y = a.shape[0], b.shape[1], c.shape[0]
        self._bounded = not plant.is_stable
        self._schedule = torch.zeros(*self.batch_size, horizon + 1, self.n_y)
        self._make_spec()
        self.set_seed(torch.seed() % 2**32 if seed is None else seed)

    def _make_spec(self) -> None:
        batch = self.batch_size
        self.observation_spec = Composite(
            y=Unbounded((*batch, self.n_y)),
            y_true=Unbounded((*batch, self.n_y)),
            setpoint=Unbounded((*batch, self.n_y)),
            u_last=Bounded(self.plant.u_min, self.plant.u_max, (*batch, self.n_u)),
            # The plant state lives in the observation, not state_spec: step_mdp would
            # otherwise carry the root x forward and the plant would freeze.
            x=Unbounded((*batch, self.n_x)),
            t=Unbounded((*batch, 1), dtype=torch.int64),
            shape=batch,
        )
        self.action_spec = Bounded(self.plant.u_min, self.plant.u_max, (*batch, self.n_u))
        self.reward_spec = Unbounded((*batch, 1))
        self.done_spec = Composite(
            done=Categorical(2, (*batch, 1), dtype=torch.bool),
            terminated=Categorical(2, (*batch, 1), dtype=torch.bool),
            shape=batch,
        )

    def _set_seed(self, seed: int | None) -> None:
        self.rng = torch.Generator().manual_seed(int(seed))

    def _output(self, x: torch.Tensor, u: torch.Tensor, t: torch.Tensor):
        y_true = _times(x, self._c_t) + _times(u, self._d_t)
        step = self.disturbances.output_step
        if step:
            y_true = y_true + step * (t >= self.disturbances.output_step_time)
        if self.random_steps[0]:
            y_true = y_true + self._steps[..., 0:1] * (t >= self._steps[..., 1:2])
        y = y_true
        if self.disturbances.noise_std:
            y = y_true + self.disturbances.noise_std * torch.randn(
                y_true.shape, generator=self.rng, dtype=y_true.dtype
            )
        return y, y_true

    def _draw_steps(self, chosen: torch.Tensor) -> None:
        """New random step disturbances (sizes and samples) for the ``chosen`` copies."""
        shape = (*self.batch_size, 1)
        drawn = []
        for size in self.random_steps:
            magnitude = size * (2 * torch.rand(shape, generator=self.rng) - 1)
            start = torch.randint(0, self.horizon, shape, generator=self.rng).float()
            drawn += [magnitude, start]
        self._steps = torch.where(chosen.unsqueeze(-1), torch.cat(drawn, -1), self._steps)

    def _draw_plants(self, copies: list[int]) -> None:
        """New plants of the family for ``copies`` (flat indices of the batch)."""
        drawn = self.randomize.sample(self.plant, len(copies), self.rng)
        for copy, plant in zip(copies, drawn, strict=True):
            matrices = companion(plant, self._order)
            for name, m in zip(("_a_t", "_b_t", "_c_t", "_d_t"), matrices, strict=True):
                per_copy = getattr(self, name).view(-1, *m.T.shape)
                per_copy[copy] = torch.as_tensor(m.T, dtype=torch.float32)

    def _setpoint_at(self, t: torch.Tensor) -> torch.Tensor:
        index = t.clamp(max=self.horizon).unsqueeze(-1).expand(*t.shape[:-1], 1, self.n_y)
        return self._schedule.gather(-2, index).squeeze(-2)

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        batch = self.batch_size
        fresh = self.setpoints.sample(batch, self.horizon + 1, self.n_y, self.rng)
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            self._schedule = fresh
        else:  # partial reset: only the chosen copies get a new schedule
            self._schedule = torch.where(reset.reshape(*batch, 1, 1), fresh, self._schedule)
        chosen = torch.ones(batch, dtype=torch.bool) if reset is None else reset.reshape(batch)
        if self.randomize is not None:
            self._draw_plants(chosen.reshape(-1).nonzero().flatten().tolist())
        if any(self.random_steps):
            self._draw_steps(chosen)
        x = torch.zeros(*batch, self.n_x)
        u = torch.zeros(*batch, self.n_u)
        t = torch.zeros(*batch, 1, dtype=torch.int64)
        y, y_true = self._output(x, u, t)
        done = torch.zeros(*batch, 1, dtype=torch.bool)
        return TensorDict(
            x=x,
            y=y,
            y_true=y_true,
            setpoint=self._setpoint_at(t),
            u_last=u,
            t=t,
            done=done,
            terminated=done.clone(),
            batch_size=batch,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        u = tensordict["action"].clamp(self.plant.u_min, self.plant.u_max)
        u_plant = u
        if self.disturbances.input_step:  # a load on the process input, not measured
            started = tensordict["t"] >= self.disturbances.input_step_time
            u_plant = u + self.disturbances.input_step * started
        if self.random_steps[1]:
            u_plant = u_plant + self._steps[..., 2:3] * (tensordict["t"] >= self._steps[..., 3:4])
        x = _times(tensordict["x"], self._a_t) + _times(u_plant, self._b_t)
        if self._bounded:
            x = x.clamp(-STATE_LIMIT, STATE_LIMIT)
        t = tensordict["t"] + 1
        y, y_true = self._output(x, u_plant, t)
        tracking_error = (tensordict["setpoint"] - y_true).abs().sum(-1, keepdim=True)
        done = torch.zeros(*self.batch_size, 1, dtype=torch.bool)
        return TensorDict(
            x=x,
            y=y,
            y_true=y_true,
            setpoint=self._setpoint_at(t),
            u_last=u,
            t=t,
            reward=-tracking_error,
            done=done,
            terminated=done.clone(),
            batch_size=self.batch_size,
        )


def _times(rows: torch.Tensor, matrix: torch.Tensor) -> torch.Tensor:
    """``rows @ matrix`` for one matrix shared by the batch, or one matrix per copy."""
    if matrix.dim() == 2:
        return rows @ matrix
    return (rows.unsqueeze(-2) @ matrix).squeeze(-2)
