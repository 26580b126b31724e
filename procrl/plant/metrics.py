"""Control-quality metrics of the public protocol, and the deterministic evaluation rollout."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from procrl.plant.protocol import SS_SAMPLES

SETTLING_BAND = 0.05  # |sp - y| within 5 % of max(|sp - y_0|, 1) [y unit, or scaled]


def evaluate_policy(env: EnvBase, policy: TensorDictModuleBase, steps: int) -> TensorDictBase:
    """One episode of ``steps`` samples per env copy with the noise-free (greedy) policy."""
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        return env.rollout(steps, policy, break_when_any_done=False)


def episode_metrics(
    rollout: TensorDictBase,
    *,
    y_scale: Sequence[float] | None = None,
    u_scale: Sequence[float] | None = None,
) -> dict[str, torch.Tensor]:
    """Per-episode figures of a ``[episodes, T]`` rollout (the protocols of
    ``procrl.plant.protocol``).

    ``iae = Σ_{t=1..T} |sp - y_t|``, ``tv = Σ_{t=0..T-1} |u_t - u_{t-1}|`` (``u_{-1}``:
    the start input), ``ss_err``: mean ``|sp - y_t|`` over the last ``SS_SAMPLES``
    samples (an offset that the controller leaves at rest),
    ``overshoot = max(y - sp, 0) / |sp - y_0|`` in the direction of the step from the
    start output ``y_0`` (absolute for a zero step), ``settling_time``: first sample
    after which ``y`` stays in the band ``5 % of max(|sp - y_0|, 1)`` (nan if it never
    does); both nan for an episode whose set-point changes, ``return = Σ r_t``. The true
    output is used, not the noisy measurement.

    With several outputs or inputs every error is divided by its output's ``y_scale``
    and every move by its input's ``u_scale`` (the reward's units): ``iae`` and ``tv``
    sum over outputs and inputs, ``ss_err`` and ``overshoot`` take the worst output, the
    settling time the last output to settle. Without scales (the SISO paper plant) the
    figures are in the output's and input's own units.

    ``control.step_info`` does not fit: its settling band is a fraction of the final
    value (here of ``max(|sp - y_0|, 1)``, absolute below 1), its settling time is the
    first sample inside the band (here the last one outside, a sample earlier), its
    overshoot is in percent, and it takes one response at a time (a batch only as a MIMO
    array whose final values are the last samples: an array of set-points as final
    values is refused).
    """
    setpoint = rollout["setpoint"].transpose(-2, -1)  # [E, n_y, T]: sp_t, aligned with y_{t+1}
    y = rollout["next", "y_true"].transpose(-2, -1)
    y_0 = rollout["y_true"][..., 0, :].unsqueeze(-1)  # the start output [E, n_y, 1]
    u = rollout["next", "u_last"].transpose(-2, -1)  # the applied (clipped) input u_t
    u_prev = torch.cat([rollout["u_last"][..., 0, :].unsqueeze(-1), u[..., :-1]], dim=-1)
    error = (setpoint - y).abs()
    moves = (u - u_prev).abs()
    step = setpoint - y_0
    if y_scale is not None:
        scale_y = torch.tensor([float(s) for s in y_scale]).unsqueeze(-1)
        error, step, above = error / scale_y, step / scale_y, (y - setpoint) / scale_y
    else:
        above = y - setpoint
    if u_scale is not None:
        moves = moves / torch.tensor([float(s) for s in u_scale]).unsqueeze(-1)
    band = step.abs().clamp(min=1.0)
    step_size = step[..., 0].abs()
    direction = torch.where(step[..., 0] < 0, -1.0, 1.0).unsqueeze(-1)
    overshoot = (direction * above).clamp(min=0).amax(-1) / torch.where(
        step_size > 0, step_size, 1.0
    )
    outside = error > SETTLING_BAND * band
    steps = torch.arange(1, y.shape[-1] + 1, dtype=torch.float32)
    last_outside = torch.where(outside, steps, torch.zeros_like(steps)).amax(-1)
    settling = torch.where(outside[..., -1], torch.full_like(last_outside, torch.nan), last_outside)
    # overshoot and settling time are step-response figures: undefined (nan) for an
    # episode whose set-point changes
    changing = (setpoint != setpoint[..., :1]).any(-1).any(-1)
    overshoot = torch.where(changing, torch.nan, overshoot.amax(-1))
    settling = torch.where(changing, torch.nan, settling.amax(-1))
    return {
        "return": rollout["next", "reward"].flatten(-2).sum(-1),
        "iae": error.sum(-1).sum(-1),
        "tv": moves.sum(-1).sum(-1),
        "ss_err": error[..., -SS_SAMPLES:].mean(-1).amax(-1),
        "overshoot": overshoot,
        "settling_time": settling,
    }


def summarize(per_episode: dict[str, torch.Tensor]) -> dict[str, float]:
    """Means over episodes (nan-aware for the settling time)."""
    return {name: float(values.nanmean()) for name, values in per_episode.items()}
