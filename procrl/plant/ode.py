"""A nonlinear process given by its ODE right-hand side: the spec, checked on creation
(:class:`ODESpec`), and the batched env that integrates it (:class:`ODEPlant`).

The right-hand side is any torch function ``f(x, u) -> dx/dt`` over a batch
(``[*B, n_x]``, ``[*B, n_u]`` → ``[*B, n_x]``), named in the config by ``_target_`` with
its parameters beside it (``_partial_: true``), as ``conf/plant/cstr.yaml`` does for
:func:`procrl.plant.cstr.cstr`. The env integrates it by a fixed-step classical
Runge-Kutta (RK4) over the whole batch at once, ``substeps`` steps per sample, with the
input held over the sample (zero-order hold). No TorchRL or torch integrator steps a
batch at a fixed step without Python per copy, hence the few lines of RK4
(:func:`procrl_runtime.rk4`, shared with the nonlinear internal model).
"""

from __future__ import annotations

import functools
import inspect
import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import control
import numpy as np
import torch
from scipy.optimize import fsolve
from torchrl.data import Unbounded

from procrl.plant.disturbances import NO_DISTURBANCES, Disturbances
from procrl.plant.process import ProcessEnv, bounds
from procrl.plant.setpoints import SetpointSchedule
from procrl.plant.spec import numbers_per
from procrl_runtime import rk4

Y_AUX_KEY = "y_aux"  # measured outputs without a set-point, [*B, n_aux]
ODE_STATE_LIMIT = 1e6  # a state beyond this, or not finite, stops the episode with an error


def _names(name: str, value: object, expected: int | None = None) -> tuple[str, ...]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence) or not value:
        raise ValueError(f"plant.{name} must be a non-empty list of names, got {value!r}")
    names = tuple(value)
    if not all(isinstance(v, str) and v for v in names) or len(set(names)) != len(names):
        raise ValueError(f"plant.{name} must hold distinct, non-empty names, got {value!r}")
    if expected is not None and len(names) != expected:
        raise ValueError(f"plant.{name} holds {len(names)} names for {expected} values")
    return names


@dataclass(frozen=True)
class ODESpec:
    """A process ``dx/dt = f(x, u)``, sampled with the input held, checked on creation.

    Parameters
    ----------
    rhs : callable
        ``f(x, u)`` in torch over a batch: ``[*B, n_x]``, ``[*B, n_u]`` → ``[*B, n_x]``.
    states : list of str
        Names of the states ``x``, in order.
    x0 : list of float
        The start: with ``start: steady``, the guess from which the steady state under
        ``u0`` is solved (it picks the branch of a plant with several); with ``given``,
        the start itself [state units].
    u0 : list of float
        The input at the start, ``u_{-1}`` [input units].
    start : {"steady", "given"}
        Start every episode at the steady state of ``u0``, or at ``x0``.
    inputs : list of str
        Names of the inputs ``u``.
    u_min, u_max : list of float
        Actuator limits per input; every applied input is clipped to its own.
    measured : list of str
        The states that are measured: the controller sees them.
    tracked : list of str
        The measured states that have a set-point (the rest reach the controller as
        ``y_aux``).
    sample_time : float > 0
        Sampling period [time unit of ``f``].
    substeps : int >= 1
        RK4 steps per sample.
    y_scale, u_scale : list of float > 0
        The size of one unit of tracking error per tracked output and of input move per
        input in the reward.
    loads : dict of str to float > 0
        The upsets the process meets: parameters of the right-hand side and the largest
        step of each (either sign), e.g. ``{feed_temperature: 3.0}`` [the parameter's
        unit]; ``env.random_loads`` trains on them.
    """

    rhs: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    states: Sequence[str]
    x0: Sequence[float]
    u0: Sequence[float]
    inputs: Sequence[str]
    u_min: Sequence[float]
    u_max: Sequence[float]
    measured: Sequence[str]
    tracked: Sequence[str]
    sample_time: float
    substeps: int = 10
    start: str = "steady"
    y_scale: float | Sequence[float] = 1.0
    u_scale: float | Sequence[float] = 1.0
    loads: Mapping[str, float] = field(default_factory=dict)
    _x_start: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not callable(self.rhs):
            raise ValueError(
                f"plant.rhs must be a function f(x, u) named by _target_ with _partial_: true, "
                f"got {self.rhs!r}"
            )
        if isinstance(self.rhs, functools.partial) and type(self.rhs) is not functools.partial:
            # hydra's _partial_ object re-authorises its target at every call (about 1 ms,
            # 16 calls a sample at 4 RK4 substeps); the target was authorised when the
            # config was instantiated, so the function is called as a plain partial
            rhs = functools.partial(self.rhs.func, *self.rhs.args, **self.rhs.keywords)
            object.__setattr__(self, "rhs", rhs)
        states = _names("states", self.states)
        inputs = _names("inputs", self.inputs)
        measured = _names("measured", self.measured)
        tracked = _names("tracked", self.tracked)
        for name, chosen, within, what in (
            ("measured", measured, states, "plant.states"),
            ("tracked", tracked, measured, "plant.measured"),
        ):
            unknown = [v for v in chosen if v not in within]
            if unknown:
                raise ValueError(
                    f"plant.{name} names {unknown[0]!r}, which is not in {what} {list(within)}"
                )
        n_x, n_u = len(states), len(inputs)
        fields = dict(
            states=states,
            inputs=inputs,
            measured=measured,
            tracked=tracked,
            x0=numbers_per("x0", self.x0, n_x, "state"),
            u0=numbers_per("u0", self.u0, n_u, "input"),
            u_min=numbers_per("u_min", self.u_min, n_u, "input"),
            u_max=numbers_per("u_max", self.u_max, n_u, "input"),
            y_scale=numbers_per(
                "y_scale", self.y_scale, len(tracked), "tracked output", positive=True
            ),
            u_scale=numbers_per("u_scale", self.u_scale, n_u, "input", positive=True),
        )
        for name, value in fields.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "loads", self._checked_loads())
        self._check_timing()
        for j, (low, high, start) in enumerate(zip(self.u_min, self.u_max, self.u0, strict=True)):
            if not low < high:
                raise ValueError(
                    f"plant.u_min[{j}] = {low} must lie below plant.u_max[{j}] = {high}"
                )
            if not low <= start <= high:
                raise ValueError(
                    f"plant.u0[{j}] = {start} lies outside [{low}, {high}]: the start input "
                    "must be one the actuator can give"
                )
        if self.start not in ("steady", "given"):
            raise ValueError(f"plant.start must be steady or given, got {self.start!r}")
        x_start = self.steady_state(self.u0, self.x0) if self.start == "steady" else self.x0
        object.__setattr__(self, "_x_start", tuple(float(v) for v in x_start))
        if self.start == "steady":
            self._check_start_stable()
        self._check_one_sample()

    def _checked_loads(self) -> tuple[tuple[str, float], ...]:
        """``plant.loads`` as ``((parameter, size), ...)``, each a parameter of the
        right-hand side with a size > 0."""
        loads = self.loads
        if isinstance(loads, tuple):  # already checked (a replace() copy)
            return loads
        if not isinstance(loads, Mapping):
            raise ValueError(
                f"plant.loads must map parameters of plant.rhs to step sizes, got {loads!r}"
            )
        checked = []
        for name, size in loads.items():
            self.parameter("plant.loads", str(name))
            if isinstance(size, bool) or not isinstance(size, int | float) or not size > 0:
                raise ValueError(f"plant.loads.{name} must be a step size > 0, got {size!r}")
            checked.append((str(name), float(size)))
        return tuple(checked)

    def _check_timing(self) -> None:
        value = self.sample_time
        if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
            raise ValueError(f"plant.sample_time must be a number > 0, got {value!r}")
        steps = self.substeps
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"plant.substeps must be an integer >= 1 (RK4 steps), got {steps!r}")

    def derivative(self, x: Sequence[float], u: Sequence[float]) -> np.ndarray:
        """``f(x, u)`` for one state, in float64."""
        as_row = [torch.tensor([list(v)], dtype=torch.float64) for v in (x, u)]
        with torch.no_grad():
            value = self.rhs(*as_row)
        return value.reshape(-1).numpy()

    def steady_state(self, u: Sequence[float], guess: Sequence[float]) -> np.ndarray:
        """The state where ``f(x, u) = 0`` nearest ``guess`` (Newton's, by ``fsolve``)."""
        x, info, converged, message = fsolve(
            lambda v: self.derivative(v, u), np.asarray(guess, dtype=float), full_output=True
        )
        if converged != 1 or not np.all(np.abs(info["fvec"]) < 1e-8 * (1 + np.abs(x))):
            raise ValueError(
                f"no steady state of the plant under u = {list(u)} near plant.x0 = "
                f"{list(guess)} ({message.strip()}): give an x0 closer to it, or start: given"
            )
        return x

    def _check_start_stable(self) -> None:
        """The steady start must attract: every eigenvalue of ``∂f/∂x`` there in the
        left half-plane (an open loop at rest on an unstable branch runs away)."""
        x = np.asarray(self._x_start)
        jacobian = _jacobian(lambda v: self.derivative(v, self.u0), x)
        largest = float(np.max(np.linalg.eigvals(jacobian).real))
        if largest >= 0:
            raise ValueError(
                f"the steady state {np.round(x, 4).tolist()} under u0 = {list(self.u0)} is "
                f"unstable (an eigenvalue of the Jacobian has real part {largest:.3g} >= 0): "
                "give an x0 near a stable branch"
            )

    def _check_one_sample(self) -> None:
        """One sample from the start under each input bound must stay finite."""
        x = torch.tensor([self._x_start], dtype=torch.float64)
        for u in (self.u_min, self.u_max):
            after = rk4(
                self.rhs, x, torch.tensor([u], dtype=torch.float64), self.sample_time, self.substeps
            )
            if not torch.isfinite(after).all() or after.abs().max() > ODE_STATE_LIMIT:
                raise ValueError(
                    f"one sample of the plant from its start under u = {list(u)} gives "
                    f"{after.reshape(-1).tolist()}: the step is unstable or not finite; "
                    "raise plant.substeps or lower plant.sample_time"
                )

    @property
    def x_start(self) -> tuple[float, ...]:
        """The start state of every episode."""
        return self._x_start

    @property
    def n_x(self) -> int:
        return len(self.states)

    @property
    def n_u(self) -> int:
        return len(self.inputs)

    @property
    def n_y(self) -> int:
        return len(self.tracked)

    @property
    def n_aux(self) -> int:
        """Measured states without a set-point (observed as ``y_aux``)."""
        return len(self.measured) - len(self.tracked)

    @property
    def period(self) -> float:
        return float(self.sample_time)

    @property
    def y_names(self) -> tuple[str, ...]:
        return self.tracked

    @property
    def u_names(self) -> tuple[str, ...]:
        return self.inputs

    @property
    def parameters(self) -> dict[str, object]:
        """The right-hand side's parameters with a value: the function's defaults, then
        what the config gives."""
        rhs = self.rhs
        function = rhs.func if isinstance(rhs, functools.partial) else rhs
        values = {
            name: p.default
            for name, p in inspect.signature(function).parameters.items()
            if p.default is not inspect.Parameter.empty
        }
        values.update(getattr(rhs, "keywords", {}))
        return values

    def parameter(self, key: str, name: str) -> float:
        """The value of the right-hand side's parameter ``name`` (``key``: the setting
        that names it, for the error)."""
        values = self.parameters
        if name not in values:
            raise ValueError(
                f"{key}={name!r} is not a parameter of plant.rhs; it has "
                f"{', '.join(sorted(values)) or 'none with a value'}"
            )
        return float(values[name])

    def perturbed(self, parameter: str, factor: float) -> ODESpec:
        """This plant with one parameter of its right-hand side multiplied by ``factor``
        (a drifting process: fouling lowers a heat-transfer coefficient, a catalyst loses
        activity). It starts where this plant starts (``start: given`` at its start
        state): the drift happened while the loop ran, and a drifted reactor may have no
        steady state there to start from (it ignites)."""
        if isinstance(factor, bool) or not isinstance(factor, int | float) or not factor > 0:
            raise ValueError(f"a parameter's drift factor must be a number > 0, got {factor!r}")
        value = self.parameter("protocol.parameters", parameter) * float(factor)
        rhs = self.rhs
        function, args = (rhs.func, rhs.args) if isinstance(rhs, functools.partial) else (rhs, ())
        keywords = {**getattr(rhs, "keywords", {}), parameter: value}
        rhs = functools.partial(function, *args, **keywords)
        return replace(self, rhs=rhs, x0=self.x_start, start="given")

    @property
    def aux_names(self) -> tuple[str, ...]:
        """The measured states without a set-point, in the order of ``y_aux``."""
        return tuple(name for name in self.measured if name not in self.tracked)

    @property
    def y_start(self) -> tuple[float, ...]:
        """The tracked outputs at the start."""
        return tuple(self._x_start[self.states.index(name)] for name in self.tracked)

    def operating_points(self, count: int = 41) -> np.ndarray:
        """Steady states ``[k, n_x]`` over the input range: for one input, ``count`` inputs
        from ``u_min`` to ``u_max``, each solved from its neighbour's (continuation from the
        start, so the branch is the start's); for several, the corners of the box."""
        if self.n_u == 1:
            grid = np.linspace(self.u_min[0], self.u_max[0], count)
            below = grid[grid <= self.u0[0]][::-1]
            above = grid[grid > self.u0[0]]
            points = []
            for side in (below, above):
                guess = np.asarray(self._x_start)
                for u in side:
                    guess = self.steady_state([u], guess)
                    points.append((u, guess))
            return np.stack([x for _, x in sorted(points, key=lambda p: p[0])])
        corners = itertools.product(*zip(self.u_min, self.u_max, strict=True))
        return np.stack([self.steady_state(list(c), self._x_start) for c in corners])

    def linearised(self, x: Sequence[float] | None = None, u: Sequence[float] | None = None):
        """The sampled linearisation at ``(x, u)`` (default: the start), as a discrete
        ``control.StateSpace`` in deviations from that point, its outputs the tracked
        states: what a linear model (the internal model, an MPC) of this plant is."""
        x = np.asarray(self._x_start if x is None else x, dtype=float)
        u = np.asarray(self.u0 if u is None else u, dtype=float)
        a = _jacobian(lambda v: self.derivative(v, u), x)
        b = _jacobian(lambda v: self.derivative(x, v), u)
        c = np.zeros((self.n_y, self.n_x))
        for row, name in enumerate(self.tracked):
            c[row, self.states.index(name)] = 1.0
        continuous = control.ss(a, b, c, np.zeros((self.n_y, self.n_u)))
        return control.sample_system(continuous, self.sample_time, method="zoh")


def _jacobian(f: Callable[[np.ndarray], np.ndarray], at: np.ndarray) -> np.ndarray:
    """Central differences of ``f`` at ``at`` (float64)."""
    columns = []
    for k in range(at.size):
        h = 1e-6 * max(1.0, abs(at[k]))
        step = np.zeros_like(at)
        step[k] = h
        columns.append((f(at + step) - f(at - step)) / (2 * h))
    return np.stack(columns, axis=-1)


class ODEPlant(ProcessEnv):
    """``N`` copies of a nonlinear process, integrated together by a fixed-step RK4.

    Description
        ``x`` is the plant's physical state (``ODESpec.states``, absolute units); the
        tracked outputs are the ``tracked`` states, the other measured ones are observed
        as ``y_aux`` ``[*B, n_aux]`` (noise-free). The observation, action, reward and
        episode end are :class:`procrl.plant.process.ProcessEnv`'s.

    Start
        Every copy at the spec's start state with ``u_{-1} = u0``.

    Refusal
        A state that leaves ``±ODE_STATE_LIMIT`` or stops being finite raises a
        ``FloatingPointError`` naming the sample and the fix, instead of training on NaN.
    """

    def __init__(
        self,
        plant: ODESpec,
        setpoints: SetpointSchedule,
        *,
        horizon: int = 200,
        batch_size: Sequence[int] = (),
        disturbances: Disturbances = NO_DISTURBANCES,
        seed: int | None = None,
    ) -> None:
        super().__init__(
            setpoints, horizon=horizon, batch_size=batch_size, disturbances=disturbances
        )
        self.plant = plant
        self.n_x, self.n_u, self.n_y = plant.n_x, plant.n_u, plant.n_y
        self.u_low = bounds(plant.u_min, self.n_u, "u_min")
        self.u_high = bounds(plant.u_max, self.n_u, "u_max")
        self.y_scale = torch.tensor(plant.y_scale)
        index = plant.states.index
        self._tracked = [index(name) for name in plant.tracked]
        self._aux = [index(name) for name in plant.measured if name not in plant.tracked]
        self.register_buffer("_x_start", torch.tensor(plant.x_start, dtype=torch.float32))
        self.register_buffer("_u_start", torch.tensor(plant.u0, dtype=torch.float32))
        self._load = self._load_base(disturbances)
        # random load steps: per copy, each parameter's size and sample, drawn at reset
        self._random_loads = [
            (name, plant.parameter("env.random_loads", name))
            for name, _ in disturbances.random_loads
        ]
        self._load_sizes = torch.tensor([size for _, size in disturbances.random_loads])
        self._load_steps = torch.zeros(*self.batch_size, 2 * len(self._random_loads))
        self._make_spec()
        if self._aux:
            self.observation_spec[Y_AUX_KEY] = Unbounded((*self.batch_size, len(self._aux)))
        self.set_seed(torch.seed() % 2**32 if seed is None else seed)

    def _initial_state(self, chosen: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        batch = self.batch_size
        if self._random_loads:
            self._draw_loads(chosen)
        return (
            self._x_start.expand(*batch, self.n_x).clone(),
            self._u_start.expand(*batch, self.n_u).clone(),
        )

    def _load_base(self, disturbances: Disturbances) -> float | None:
        """The nominal value of the parameter a load step acts on (None: no load step)."""
        if not disturbances.load_step:
            return None
        return self.plant.parameter("protocol.load", disturbances.load)

    def _draw_loads(self, chosen: torch.Tensor) -> None:
        """New random load steps (a size in ``[-s, s]`` and a sample per parameter) for
        the ``chosen`` copies."""
        shape = (*self.batch_size, len(self._random_loads))
        sizes = self._load_sizes * (2 * torch.rand(shape, generator=self.rng) - 1)
        starts = torch.randint(0, self.horizon, shape, generator=self.rng).float()
        drawn = torch.cat([sizes, starts], -1)
        self._load_steps = torch.where(chosen.unsqueeze(-1), drawn, self._load_steps)

    def _advance(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        params = {}
        if self._load is not None:  # the load steps in for the move of its sample on
            started = self._t_move >= self.disturbances.load_step_time
            params[self.disturbances.load] = self._load + self.disturbances.load_step * started
        count = len(self._random_loads)
        for k, (name, nominal) in enumerate(self._random_loads):
            started = self._t_move >= self._load_steps[..., count + k : count + k + 1]
            step = self._load_steps[..., k : k + 1] * started
            params[name] = params.get(name, nominal) + step
        x = rk4(self.plant.rhs, x, u, self.plant.sample_time, self.plant.substeps, **params)
        if not bool(torch.isfinite(x).all()) or bool(x.abs().max() > ODE_STATE_LIMIT):
            raise FloatingPointError(
                f"the plant's state left the finite range within one sample "
                f"(dt = {self.plant.sample_time}, {self.plant.substeps} RK4 steps): raise "
                "plant.substeps or lower plant.sample_time, or check plant.rhs"
            )
        return x

    def _measure(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return x[..., self._tracked]

    def _observe(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return {Y_AUX_KEY: x[..., self._aux]} if self._aux else {}
