"""Control-quality metrics of the public protocol, and the deterministic evaluation rollout."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from procrl.plant.protocol import SS_SAMPLES

SETTLING_BAND = 0.05  # |sp - y| within 5 % of max(|sp|, 1) [y unit]


def evaluate_policy(env: EnvBase, policy: TensorDictModuleBase, steps: int) -> TensorDictBase:
    """One episode of ``steps`` samples per env copy with the noise-free (greedy) policy."""
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        return env.rollout(steps, policy, break_when_any_done=False)


def episode_metrics(rollout: TensorDictBase) -> dict[str, torch.Tensor]:
    """Per-episode figures of a ``[episodes, T]`` rollout (the protocols of
    ``procrl.plant.protocol``).

    ``iae = Σ_{t=1..T} |sp - y_t|``, ``tv = Σ_{t=0..T-1} |u_t - u_{t-1}|`` (``u_{-1} = 0``),
    ``ss_err``: mean ``|sp - y_t|`` over the last ``SS_SAMPLES`` samples (an offset that
    the controller leaves at rest),
    ``overshoot = max(y - sp, 0) / |sp|`` (absolute for ``sp = 0``), ``settling_time``:
    first sample after which ``y`` stays in the band (nan if it never does); both nan
    for an episode whose set-point changes,
    ``return = Σ r_t``. The true output is used, not the noisy measurement.

    ``control.step_info`` does not fit: its settling band is a fraction of the final
    value (here of ``max(|sp|, 1)``, absolute below 1), its settling time is the first
    sample inside the band (here the last one outside, a sample earlier), its overshoot
    is in percent, and it takes one response at a time (a batch only as a MIMO array whose
    final values are the last samples: an array of set-points as final values is refused).
    """
    setpoint = rollout["setpoint"].flatten(-2)  # sp_t, aligned with y_{t+1}
    y = rollout["next", "y_true"].flatten(-2)
    u = rollout["next", "u_last"].flatten(-2)  # the applied (clipped) input u_t
    error = (setpoint - y).abs()
    u_prev = torch.cat([torch.zeros_like(u[..., :1]), u[..., :-1]], dim=-1)
    scale = setpoint.abs().clamp(min=1.0)
    setpoint_size = setpoint[..., 0].abs()
    overshoot = (y - setpoint).clamp(min=0).amax(-1) / torch.where(
        setpoint_size > 0, setpoint_size, 1.0
    )
    outside = error > SETTLING_BAND * scale
    steps = torch.arange(1, y.shape[-1] + 1, dtype=torch.float32)
    last_outside = torch.where(outside, steps, torch.zeros_like(steps)).amax(-1)
    settling = torch.where(outside[..., -1], torch.full_like(last_outside, torch.nan), last_outside)
    # overshoot and settling time are step-response figures: undefined (nan) for an
    # episode whose set-point changes
    changing = (setpoint != setpoint[..., :1]).any(-1)
    overshoot = torch.where(changing, torch.nan, overshoot)
    settling = torch.where(changing, torch.nan, settling)
    return {
        "return": rollout["next", "reward"].flatten(-2).sum(-1),
        "iae": error.sum(-1),
        "tv": (u - u_prev).abs().sum(-1),
        "ss_err": error[..., -SS_SAMPLES:].mean(-1),
        "overshoot": overshoot,
        "settling_time": settling,
    }


def summarize(per_episode: dict[str, torch.Tensor]) -> dict[str, float]:
    """Means over episodes (nan-aware for the settling time)."""
    return {name: float(values.nanmean()) for name, values in per_episode.items()}
