"""Objectives: TorchRL's DDPG and TD3 losses with TD(0) targets and soft target updates."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict.nn import TensorDictModule
from torchrl.data import TensorSpec
from torchrl.objectives import DDPGLoss, LossModule, SoftUpdate, TD3Loss, ValueEstimators

from procrl.rl.agents import actuator_span


@dataclass
class Objective:
    """A loss module, its target-network updater and how the training loop reads it.

    The actor loss has no gradient on the critic's weights (TorchRL's losses run the
    critic with detached weights there), so one ``backward()`` of the summed losses
    updates both networks correctly.
    """

    loss: LossModule
    target_updater: SoftUpdate
    critic_loss_key: str
    policy_delay: int = 1  # actor (and targets) updated every policy_delay critic updates
    actor_loss_key: str = "loss_actor"
    _actor: list = field(init=False, repr=False)
    _critic: list = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # Collected once: the update clips and checks these lists at every step.
        critic = getattr(self.loss, "value_network_params", None)
        if critic is None:
            critic = self.loss.qvalue_network_params
        self._actor = list(self.loss.actor_network_params.flatten_keys().values())
        self._critic = list(critic.flatten_keys().values())

    def actor_parameters(self) -> list:
        return self._actor

    def critic_parameters(self) -> list:
        return self._critic


def _check(gamma: float, tau: float) -> None:
    if not 0 < gamma < 1:
        raise ValueError(f"algo.loss.gamma must be in (0, 1), got {gamma}")
    if not 0 < tau <= 1:
        raise ValueError(f"algo.loss.tau must be in (0, 1], got {tau}")


def make_ddpg_loss(
    actor: TensorDictModule,
    critic: TensorDictModule,
    action_spec: TensorSpec,
    *,
    gamma: float = 0.95,
    tau: float = 0.005,
) -> Objective:
    """DDPG (the paper's deterministic actor-critic) with target actor and critic.

    ``tau`` is the Polyak rate of the targets: ``theta' <- (1 - tau) theta' + tau theta``.
    """
    _check(gamma, tau)
    loss = DDPGLoss(actor, critic, loss_function="l2", delay_actor=True, delay_value=True)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return Objective(loss, SoftUpdate(loss, tau=tau), critic_loss_key="loss_value")


def make_td3_loss(
    actor: TensorDictModule,
    critic: TensorDictModule,
    action_spec: TensorSpec,
    *,
    gamma: float = 0.95,
    tau: float = 0.005,
    policy_noise: float = 0.05,
    noise_clip: float = 0.125,
    policy_delay: int = 2,
) -> Objective:
    """TD3: twin critics, target policy smoothing, delayed actor updates.

    ``policy_noise`` and ``noise_clip`` are fractions of the actuator range (TorchRL's
    defaults assume actions in ``[-1, 1]``).
    """
    _check(gamma, tau)
    if policy_delay < 1:
        raise ValueError(f"algo.loss.policy_delay must be >= 1, got {policy_delay}")
    span = actuator_span(action_spec)
    loss = TD3Loss(
        actor,
        critic,
        action_spec=action_spec,
        num_qvalue_nets=2,
        policy_noise=policy_noise * span,
        noise_clip=noise_clip * span,
        loss_function="l2",
        deactivate_vmap=True,  # nn.LSTM does not support vmap over the Q ensemble
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return Objective(
        loss,
        SoftUpdate(loss, tau=tau),
        critic_loss_key="loss_qvalue",
        policy_delay=policy_delay,
    )


@dataclass
class Optimizers:
    """Adam for the actor and for the critic."""

    actor: torch.optim.Optimizer
    critic: torch.optim.Optimizer


def make_optimizers(objective: Objective, *, lr_actor: float, lr_critic: float) -> Optimizers:
    """Adam per network at constant learning rates (checked by ``AlgoSettings``).

    ``fused=True``: one kernel per step for all of a network's tensors. torch's default
    on the CPU is a per-tensor loop: 1.85 ms a step for both LSTM-150 networks here,
    foreach 1.65 ms, fused 0.6 ms (a 500-step timing loop); the update runs 1.17× as
    fast as with foreach, with the same arithmetic to 4e-9 after 200 steps.
    """
    actor = torch.optim.Adam(objective.actor_parameters(), lr=lr_actor, fused=True)
    critic = torch.optim.Adam(objective.critic_parameters(), lr=lr_critic, fused=True)
    return Optimizers(actor, critic)
