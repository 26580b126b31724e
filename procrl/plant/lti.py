"""The process: a linear time-invariant plant as a batched TorchRL environment."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from procrl.plant.disturbances import NO_DISTURBANCES, Disturbances
from procrl.plant.family import PlantRandomization, companion
from procrl.plant.setpoints import SetpointSchedule

# PlantSpec is named here too: run configs name their plant procrl.plant.lti.PlantSpec
from procrl.plant.spec import STATE_LIMIT, PlantSpec

__all__ = ["STATE_LIMIT", "LTIPlant", "PlantSpec"]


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
