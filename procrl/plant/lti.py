"""The process: a linear time-invariant plant as a batched TorchRL environment."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from procrl.plant.disturbances import NO_DISTURBANCES, Disturbances
from procrl.plant.family import PARAMETERS, PlantRandomization, companion
from procrl.plant.process import ProcessEnv, bounds
from procrl.plant.setpoints import SetpointSchedule

# PlantSpec is named here too: run configs name their plant procrl.plant.lti.PlantSpec
from procrl.plant.spec import STATE_LIMIT, PlantSpec

__all__ = ["STATE_LIMIT", "LTIPlant", "PlantSpec"]


class LTIPlant(ProcessEnv):
    """``N`` copies of a discrete LTI plant stepped in one batched matrix product.

    Description
        A SISO transfer function (:class:`PlantSpec`) or a transfer-function matrix
        (:class:`procrl.plant.mimo.TransferMatrix`) converted once to state space
        ``x_{t+1} = A x_t + B u_t``, ``y_{t+1} = C x_{t+1} + D u_t + d_{t+1}``, where ``d``
        is an optional step output disturbance. Every copy tracks its own set-point
        schedule. Shapes carry trailing ``n_y``/``n_u`` dimensions (1 and 1 for SISO).
        The observation, action, reward and episode end are
        :class:`procrl.plant.process.ProcessEnv`'s.

    Start
        At rest: ``x_0 = 0``, ``u_{-1} = 0``; a new set-point schedule is drawn per copy.

    Arguments
        ``plant`` (:class:`PlantSpec` or :class:`procrl.plant.mimo.TransferMatrix`),
        ``setpoints`` (:class:`SetpointSchedule`),
        ``horizon`` (steps of set-point schedule to draw), ``batch_size``,
        ``disturbances`` (:class:`procrl.plant.disturbances.Disturbances`: measurement
        noise, fixed and random steps on the output and the applied input; the observed
        ``u_last`` stays the actuator's), ``randomize`` (a family drawn per copy, SISO
        plants only), ``seed``.
    """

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
        privileged: bool = False,
    ) -> None:
        # horizon comes checked from procrl.config.EnvSettings or the protocol, the
        # disturbances by their own class, randomize from PlantRandomization.from_config
        super().__init__(
            setpoints,
            horizon=horizon,
            batch_size=batch_size,
            disturbances=disturbances,
            privileged=privileged,
        )
        if disturbances.load_step:
            raise ValueError(
                "a load step acts on a parameter of an ODE plant's right-hand side; this "
                "plant is linear: use an input or output step (protocol.input_disturbance_size, "
                "protocol.disturbance_size)"
            )
        self.plant = plant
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
        self.u_low = bounds(plant.u_min, self.n_u, "u_min")
        self.u_high = bounds(plant.u_max, self.n_u, "u_max")
        scale = getattr(plant, "y_scale", None)
        self.y_scale = None if scale is None else torch.as_tensor(scale, dtype=torch.float32)
        self._bounded = not plant.is_stable
        self._drawn = torch.zeros(*self.batch_size, PARAMETERS)  # nominal: all zero
        self._make_spec()
        self.set_seed(torch.seed() % 2**32 if seed is None else seed)

    def _draw_plants(self, copies: list[int]) -> None:
        """New plants of the family for ``copies`` (flat indices of the batch)."""
        draws = self.randomize.draw(len(copies), self.rng)
        drawn = self.randomize.plants(self.plant, draws)
        self._drawn.view(-1, PARAMETERS)[copies] = self.randomize.parameters(draws)
        for copy, plant in zip(copies, drawn, strict=True):
            matrices = companion(plant, self._order)
            for name, m in zip(("_a_t", "_b_t", "_c_t", "_d_t"), matrices, strict=True):
                per_copy = getattr(self, name).view(-1, *m.T.shape)
                per_copy[copy] = torch.as_tensor(m.T, dtype=torch.float32)

    def _initial_state(self, chosen: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.randomize is not None:
            self._draw_plants(chosen.reshape(-1).nonzero().flatten().tolist())
        return torch.zeros(*self.batch_size, self.n_x), torch.zeros(*self.batch_size, self.n_u)

    def _plant_parameters(self) -> torch.Tensor:
        return self._drawn.clone()

    def _advance(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        x = _times(x, self._a_t) + _times(u, self._b_t)
        return x.clamp(-STATE_LIMIT, STATE_LIMIT) if self._bounded else x

    def _measure(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return _times(x, self._c_t) + _times(u, self._d_t)


def _times(rows: torch.Tensor, matrix: torch.Tensor) -> torch.Tensor:
    """``rows @ matrix`` for one matrix shared by the batch, or one matrix per copy."""
    if matrix.dim() == 2:
        return rows @ matrix
    return (rows.unsqueeze(-2) @ matrix).squeeze(-2)
