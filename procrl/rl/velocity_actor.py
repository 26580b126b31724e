"""The velocity actor's output stage (``network.actor=velocity``): a gain-scheduled PI
step in velocity form, offset-free by construction (see :mod:`procrl.rl.networks`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
from torch import nn

if TYPE_CHECKING:
    from procrl.rl.networks import Dims


class VelocityOutput(nn.Module):
    """The velocity form (see :mod:`procrl.rl.networks`): ``u_t = clip(u_{t-1} + du_t)`` with

    ``du_t = k_i(s) e_t + sum_j c_j(s) d_j``,

    ``d_j`` every first difference the state holds: of ``e`` and of ``y`` along the
    window (``d_y`` each; ``e_t - e_{t-1}`` with ``c = k_p`` is the PI's proportional
    term) and of the past inputs (``d_a - 1``). All vanish at rest, so a rest point
    inside the bounds has ``k_i(s) e = 0``. With them the transient is free even while
    the error cannot yet move (inside a dead time ``u_{t-1} - u_{t-2}`` lets the input
    come back from a first kick).

    ``raw`` holds ``k_i`` and the ``c_j`` before their squashing, per input. Gains on
    ``y``-differences are in ``[u unit / y unit]``, in proportion to ``span``, one
    actuator range per set-point scale (``(u_max - u_min) / y_scale``), and bounded by
    ``k_max = 10 span``: a full-range move on a tenth of the set-point range in one
    sample. ``k_i = k_max sigmoid(raw)`` (floored at ``1e-4 k_max``, never zero) and
    ``c = 0.1 span sinh(raw)`` (on input differences ``0.1 sinh(raw)``, bounded by 10):
    exponential in ``raw`` over most of their range, so an update moves a gain by a
    relative step whatever its size.
    """

    KI_FLOOR = 1e-4
    # Gains at initialisation, in actuator spans per set-point scale: a slow integral
    # action (a full-scale error moves u by 5 % of its range a sample) and a moderate
    # proportional one, so the first policy is a stable, sluggish PI on any plant whose
    # gain is of the order of the set-point range over the actuator range.
    KI_INIT, KP_INIT = 0.05, 0.25

    def __init__(self, dims: Dims) -> None:
        super().__init__()
        if dims.d_a < 1:
            raise ValueError(
                "network.actor=velocity adds its increment to the last input u_{t-1}, which "
                "needs it in the state: set state.d_a >= 1, or use network.actor=absolute"
            )
        if dims.n_u > 1 or isinstance(dims.y_scale, tuple):
            raise ValueError(
                f"network.actor=velocity is a gain-scheduled SISO PI; this plant has {dims.n_u} "
                "input(s) and measures more than one output: use network.actor=absolute "
                "(offset-free inside structure=internal_model)"
            )
        if dims.n_features != 2 * dims.n_u:
            raise ValueError(
                f"network.actor=velocity pairs each input with one output's error, but the "
                f"plant has {dims.n_features // 2} outputs and {dims.n_u} inputs: use "
                "network.actor=absolute"
            )
        self.n_u = dims.n_u
        self.window_terms, self.input_terms = 2 * (dims.window - 1), dims.d_a - 1
        self.raw_size = dims.n_u * (1 + self.window_terms + self.input_terms)
        self.u_min, self.u_max = dims.u_min, dims.u_max
        self.span = (dims.u_max - dims.u_min) / dims.y_scale
        self.k_max = 10.0 * self.span
        units = [0.1 * self.span] * self.window_terms + [0.1] * self.input_terms
        self.units = units  # plain floats, not a buffer, as networks._Scaling's
        self.raw_max = math.asinh(100.0)  # |c| <= 100 units: k_max, or 10 on inputs

    def gains(self, raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(k_i, c)`` for the network's raw output: ``[*, n_u]`` and ``[*, n_u, terms]``,
        the terms ordered as :meth:`differences` returns them."""
        raw = raw.unflatten(-1, (self.n_u, -1))
        k_i = self.k_max * (self.KI_FLOOR + (1 - self.KI_FLOOR) * torch.sigmoid(raw[..., 0]))
        units = raw.new_tensor(self.units)
        return k_i, units * torch.sinh(raw[..., 1:].clamp(-self.raw_max, self.raw_max))

    @staticmethod
    def differences(window: torch.Tensor, u_history: torch.Tensor) -> torch.Tensor:
        """``[*, n_u, terms]``: ``e_t - e_{t-1}``, …, then ``y_t - y_{t-1}``, …, then
        ``u_{t-1} - u_{t-2}``, … (newest first), the same for every input."""
        n_y = window.shape[-1] // 2
        steps = window.flip(-2).diff(dim=-2).neg()  # newest first: x_t - x_{t-1}, …
        errors, outputs = steps[..., n_y:], steps[..., :n_y]
        inputs = u_history.flip(-2).diff(dim=-2).neg()
        terms = torch.cat([errors, outputs, inputs], dim=-2)  # [*, terms, n]
        return terms.transpose(-1, -2)

    def raw_for(self, k_i: float, k_p: float, *, proportional: bool = True) -> list[float]:
        """The raw outputs (per input) for a plain PI: ``k_i``, ``k_p`` on
        ``e_t - e_{t-1}`` (unless not ``proportional``), every other term zero."""
        share = (k_i / self.k_max - self.KI_FLOOR) / (1 - self.KI_FLOOR)
        if (
            not 0 < share < 1
            or not abs(k_p) < self.k_max
            or (proportional and not self.window_terms)
        ):
            raise ValueError(
                f"gains k_i={k_i}, k_p={k_p} outside the velocity actor's range "
                f"(0, {self.k_max:.4g}) and (-{self.k_max:.4g}, {self.k_max:.4g}), or no "
                "error difference in the state (state.d_y = 0)"
            )
        raw = [math.log(share / (1 - share))] + [0.0] * (self.window_terms + self.input_terms)
        if proportional:
            raw[1] = math.asinh(k_p / self.units[0])
        return raw

    def init_layer(self, layer: nn.Linear, gains: tuple[float, float] | None = None) -> None:
        """Biases of the last layer set so the first policy is the PI ``(k_p, k_i)``
        [u unit / y unit] (about: the weights add a little), by default the gains above."""
        k_p, k_i = gains or (self.KP_INIT * self.span, self.KI_INIT * self.span)
        if not self.window_terms:  # no error difference (d_y = 0): the integral gain only
            raw = self.raw_for(k_i, 0.0, proportional=False)
        else:
            raw = self.raw_for(k_i, k_p)
        with torch.no_grad():
            layer.bias.copy_(torch.tensor(raw * self.n_u, dtype=layer.bias.dtype))

    def forward(
        self, raw: torch.Tensor, window: torch.Tensor, u_history: torch.Tensor | None
    ) -> torch.Tensor:
        k_i, c = self.gains(raw)
        error = window[..., -1, window.shape[-1] // 2 :]
        moves = (c * self.differences(window, u_history)).sum(-1)
        u = u_history[..., -1, :] + k_i * error + moves
        # The clip is the anti-windup; its gradient is zero beyond the bounds, as a
        # saturated tanh's is for the absolute actor.
        return u.clamp(self.u_min, self.u_max)
