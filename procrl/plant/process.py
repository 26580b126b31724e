"""What every simulated process shares as a batched TorchRL environment: the
observation layout, the set-point schedules, the disturbances and the input bounds.

A subclass says how its state starts, moves and is measured (:class:`ProcessEnv`'s
three hooks); :class:`procrl.plant.lti.LTIPlant` steps a linear state space (SISO or a
transfer-function matrix), :class:`procrl.plant.ode.ODEPlant` integrates a nonlinear ODE.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from procrl.plant.disturbances import NO_DISTURBANCES, Disturbances
from procrl.plant.family import PARAMETERS
from procrl.plant.setpoints import SetpointSchedule

PLANT_KEY = "plant_parameters"  # the privileged observation of an asymmetric critic


class ProcessEnv(EnvBase):
    """``N`` copies of a process, each tracking its own set-point schedule.

    Observation (time convention: the tensordict of step ``t`` holds what the
    controller knows when it chooses ``u_t``)

        ============ ================== ==================================================
        key          shape              meaning
        ============ ================== ==================================================
        ``y``        ``[*B, n_y]``      measured tracked outputs ``y_t`` (true + noise)
        ``y_true``   ``[*B, n_y]``      noise-free ``y_t``; the reward uses it
        ``setpoint`` ``[*B, n_y]``      set-point ``sp_t`` per tracked output [y unit]
        ``u_last``   ``[*B, n_u]``      inputs applied at the previous step ``u_{t-1}``
                                        (after clipping; the start input at reset)
        ``x``        ``[*B, n_x]``      process state ``x_t``
        ``t``        ``[*B, 1]``        sample index ``t`` since reset (int64)
        ============ ================== ==================================================

    With ``privileged``, also ``plant_parameters`` ``[*B, 3 + n_y + n_u]``: what no
    deployed controller measures, for an asymmetric critic (``network.critic_sees_plant``)
    — each copy's drawn plant (log gain factor, log time-constant factor, dead time
    added; zeros for the nominal plant), then the unmeasured loads acting at ``t`` on each
    output and each input (fixed and random steps).

    Action
        ``action`` ``[*B, n_u]``: the inputs ``u_t``, each clipped to its own
        ``[u_min_j, u_max_j]`` before it is applied.

    Reward
        ``-Σ_i |sp_i,t - y_true_i,t+1| / s_y,i``: the tracking part of the paper's eq. 11
        (``s_y = 1`` for a SISO plant: the paper's reward exactly), taken after the move so
        that it credits the action that caused it. The input-increment penalty is added by
        :class:`procrl.plant.transforms.InputIncrementPenalty`.

    Episode end
        Never terminated; truncation at ``T`` steps comes from ``StepCounter``.

    Subclasses set ``n_x``, ``n_y``, ``n_u``, the bounds ``u_low``/``u_high`` (tensors
    ``[n_u]``) and the scales ``y_scale`` (``[n_y]``) before calling :meth:`_make_spec`,
    and implement :meth:`_initial_state`, :meth:`_advance` and :meth:`_measure`.
    """

    batch_locked = True

    def __init__(
        self,
        setpoints: SetpointSchedule,
        *,
        horizon: int,
        batch_size: Sequence[int],
        disturbances: Disturbances = NO_DISTURBANCES,
        privileged: bool = False,
    ) -> None:
        super().__init__(batch_size=torch.Size(batch_size))
        self.privileged = privileged
        self.setpoints = setpoints
        self.horizon = horizon
        self.disturbances = disturbances
        self.random_steps = (disturbances.random_output_step, disturbances.random_input_step)
        # per copy: output step size and sample, input step size and sample
        self._steps = torch.zeros(*self.batch_size, 4)

    # -- what a subclass implements ------------------------------------------------------

    def _initial_state(self, chosen: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(x_0, u_{-1})`` of every copy, ``[*B, n_x]`` and ``[*B, n_u]``; ``chosen``
        (``[*B]``) marks the copies being reset (a subclass may draw anew for those)."""
        raise NotImplementedError

    def _advance(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``x_{t+1}`` from ``x_t`` and the input ``u_t`` the process receives."""
        raise NotImplementedError

    def _measure(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """The true tracked outputs ``[*B, n_y]`` of state ``x`` (``u``: the input that led
        there, for a direct feedthrough)."""
        raise NotImplementedError

    def _observe(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Further observation keys of state ``x`` (their specs set by the subclass)."""
        return {}

    def _plant_parameters(self) -> torch.Tensor:
        """Each copy's drawn plant, ``[*B, PARAMETERS]`` (a subclass with a family sets them)."""
        return torch.zeros(*self.batch_size, PARAMETERS)

    def _loads(self, t: torch.Tensor) -> torch.Tensor:
        """The unmeasured steps acting at sample ``t``: ``[*B, n_y + n_u]``."""
        d, steps = self.disturbances, self._steps
        output = d.output_step * (t >= d.output_step_time).float()
        applied = d.input_step * (t >= d.input_step_time).float()
        if self.random_steps[0]:
            output = output + steps[..., 0:1] * (t >= steps[..., 1:2])
        if self.random_steps[1]:
            applied = applied + steps[..., 2:3] * (t >= steps[..., 3:4])
        return torch.cat(
            [output.expand(*t.shape[:-1], self.n_y), applied.expand(*t.shape[:-1], self.n_u)], -1
        )

    # -- the shared machinery ------------------------------------------------------------

    def _make_spec(self) -> None:
        batch = self.batch_size
        low, high = self.u_low.expand(*batch, self.n_u), self.u_high.expand(*batch, self.n_u)
        self.observation_spec = Composite(
            y=Unbounded((*batch, self.n_y)),
            y_true=Unbounded((*batch, self.n_y)),
            setpoint=Unbounded((*batch, self.n_y)),
            u_last=Bounded(low.clone(), high.clone(), (*batch, self.n_u)),
            # The state lives in the observation, not state_spec: step_mdp would
            # otherwise carry the root x forward and the process would freeze.
            x=Unbounded((*batch, self.n_x)),
            t=Unbounded((*batch, 1), dtype=torch.int64),
            shape=batch,
        )
        if self.privileged:
            size = PARAMETERS + self.n_y + self.n_u
            self.observation_spec[PLANT_KEY] = Unbounded((*batch, size))
        self.action_spec = Bounded(low.clone(), high.clone(), (*batch, self.n_u))
        self.reward_spec = Unbounded((*batch, 1))
        self.done_spec = Composite(
            done=Categorical(2, (*batch, 1), dtype=torch.bool),
            terminated=Categorical(2, (*batch, 1), dtype=torch.bool),
            shape=batch,
        )
        self._schedule = torch.zeros(*batch, self.horizon + 1, self.n_y)

    def _set_seed(self, seed: int | None) -> None:
        self.rng = torch.Generator().manual_seed(int(seed))

    def _output(self, x: torch.Tensor, u: torch.Tensor, t: torch.Tensor):
        y_true = self._measure(x, u)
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
        x, u = self._initial_state(chosen)
        if any(self.random_steps):
            self._draw_steps(chosen)
        t = torch.zeros(*batch, 1, dtype=torch.int64)
        return self._observation(x, u, u, t)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        u = tensordict["action"].clamp(self.u_low, self.u_high)
        u_plant = u
        if self.disturbances.input_step:  # a load on the process input, not measured
            started = tensordict["t"] >= self.disturbances.input_step_time
            u_plant = u + self.disturbances.input_step * started
        if self.random_steps[1]:
            u_plant = u_plant + self._steps[..., 2:3] * (tensordict["t"] >= self._steps[..., 3:4])
        self._t_move = tensordict["t"]  # the sample of this move, for a subclass's loads
        x = self._advance(tensordict["x"], u_plant)
        next_td = self._observation(x, u, u_plant, tensordict["t"] + 1)
        tracking_error = self._tracking_error(tensordict["setpoint"], next_td["y_true"])
        next_td.set("reward", -tracking_error)
        return next_td

    def _observation(
        self, x: torch.Tensor, u: torch.Tensor, u_plant: torch.Tensor, t: torch.Tensor
    ) -> TensorDictBase:
        """The observation of sample ``t`` in state ``x``, after the actuator's ``u``
        (``u_plant`` reached the process), never done."""
        y, y_true = self._output(x, u_plant, t)
        done = torch.zeros(*self.batch_size, 1, dtype=torch.bool)
        if self.privileged:
            hidden = torch.cat([self._plant_parameters(), self._loads(t)], -1)
            extra = {PLANT_KEY: hidden}
        else:
            extra = {}
        return TensorDict(
            x=x,
            y=y,
            y_true=y_true,
            setpoint=self._setpoint_at(t),
            u_last=u,
            t=t,
            **self._observe(x),
            **extra,
            done=done,
            terminated=done.clone(),
            batch_size=self.batch_size,
        )

    def _tracking_error(self, setpoint: torch.Tensor, y_true: torch.Tensor) -> torch.Tensor:
        """``Σ_i |sp_i - y_i| / s_y,i`` ``[*B, 1]`` (no division for unit scales: the SISO
        paper reward stays exactly the paper's)."""
        error = (setpoint - y_true).abs()
        if self.y_scale is not None:
            error = error / self.y_scale
        return error.sum(-1, keepdim=True)


def bounds(values: float | Sequence[float], n: int, name: str) -> torch.Tensor:
    """One bound per input as a float32 tensor ``[n]`` (a number applies to all)."""
    tensor = torch.as_tensor(values, dtype=torch.float32).reshape(-1)
    if tensor.numel() == 1:
        return tensor.expand(n).clone()
    if tensor.numel() != n:
        raise ValueError(f"plant.{name} holds {tensor.numel()} values for {n} inputs")
    return tensor
