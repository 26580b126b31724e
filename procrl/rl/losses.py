"""Objectives: TorchRL's DDPG and TD3 losses with TD(0) targets and soft target updates."""

from __future__ import annotations

from copy import deepcopy
from dataclasses import dataclass, field

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torch.func import functional_call
from torchrl.data import TensorSpec
from torchrl.envs.utils import step_mdp
from torchrl.objectives import DDPGLoss, LossModule, SoftUpdate, TD3Loss, ValueEstimators
from torchrl.objectives.utils import distance_loss

from procrl.rl.agents import actuator_span


class DirectDDPGLoss(DDPGLoss):
    """TorchRL's ``DDPGLoss`` (same targets, losses, keys, diagnostics and state dict)
    calling the trained networks directly instead of through a parameter swap.

    ``DDPGLoss`` calls every network functionally: each call swaps a parameter set into
    the module and back (``TensorDictParams.to_module``). For the trained parameters the
    modules already hold exactly those tensors (checked at construction), so those swaps
    are pure overhead: without them procrl's update ran at 0.88 instead of 0.77 of
    plain torch's rate at LSTM 150 (``benchmarks/update_throughput.py`` at 7dfe839 and
    523a0b5; ``docs/experiments.md``).

    The target networks, which TorchRL's value estimator swaps in at every update, are
    a private copy of the actor-critic whose parameters share storage with the loss's
    target parameters, tied once: the soft update's in-place lerp and
    ``load_state_dict`` (which copies in place) move both; a ``.to(device)`` of the loss
    would not (procrl trains on the CPU and never moves it). Its next-state value goes to
    TorchRL's TD(0) estimator as ``next_value``, so the target formula stays TorchRL's.

    The critic is two-stage (``procrl.rl.agents.make_critic``: a state stage that does not
    read the action, then the value head). Within one ``forward`` call the critic loss
    hands its state encoding, detached, to the actor loss, which runs only the head on
    ``(s_t, mu(s_t))``: the encoding does not depend on the actor, so the gradient is
    unchanged and the update makes one RNN pass fewer. The head runs there with
    detached weights (``torch.func.functional_call``), as TorchRL's actor loss runs the
    critic with its detached parameters: the actor loss has no gradient on the critic,
    so one ``backward()`` of the summed losses is the right update for both networks.
    ``loss_actor`` called on its own encodes for itself through TorchRL's detached
    parameter swap.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        for name in ("actor_network", "value_network"):
            held = {id(p) for p in getattr(self, name).parameters()}
            params = getattr(self, name + "_params").flatten_keys().values()
            if not all(id(p) in held for p in params):  # a torchrl that no longer shares them
                raise RuntimeError(f"DDPGLoss.{name} does not hold its own parameters")
        sequential = isinstance(self.value_network, TensorDictSequential)
        stages = list(self.value_network.module) if sequential else []
        if (
            len(stages) != 2
            or set(self.actor_network.out_keys) & set(stages[0].in_keys)
            or len(stages[0].out_keys) != 1
        ):
            raise ValueError(
                "DirectDDPGLoss needs a two-stage critic (state encoder, then value head), "
                "as procrl.rl.agents.make_critic builds"
            )
        head = stages[1]
        self.__dict__["_value_head"] = head  # value_network's own, not a second submodule
        # detached views of the head's weights: they follow the in-place optimizer steps
        self.__dict__["_detached_head"] = {n: p.detach() for n, p in head.named_parameters()}
        self._encoding_key = stages[0].out_keys[0]
        self._handed: list | None = None  # [] within one forward() call, else None

    def _tie_targets(self) -> nn.Module:
        """The target actor-critic copy on the loss's target parameters, built at the first
        update (by then the target updater is attached; reading the targets before that
        makes TorchRL warn that none is)."""
        target = deepcopy(self.actor_critic).requires_grad_(False)
        slots = dict(target.named_parameters()) | dict(target.named_buffers())
        for key, tensor in self._cached_target_params.flatten_keys(".").items():
            if key not in slots:  # a torchrl whose target layout no longer matches the module
                raise RuntimeError(f"DDPGLoss target parameter {key!r} has no module slot")
            slots[key].data = tensor.data
        self.__dict__["_target_actor_critic"] = target  # not a submodule: no state-dict keys
        return target

    def forward(self, tensordict):
        """TorchRL's ``DDPGLoss.forward`` (critic loss, then actor loss, on one batch),
        the critic loss's state encoding handed to the actor loss within this call only."""
        self._handed = []
        try:
            return super().forward(tensordict)
        finally:
            self._handed = None

    def target_next_value(self, tensordict) -> torch.Tensor:
        """Q'(s', mu'(s')) from the tied target copy (what the estimator would swap in)."""
        next_td = step_mdp(tensordict.select("next", strict=False), keep_other=False)
        target = self.__dict__.get("_target_actor_critic")
        if target is None:
            target = self._tie_targets()
        with torch.no_grad():
            target(next_td)
        return next_td.get(self.tensor_keys.state_action_value)

    def loss_value(self, tensordict):
        weights = self._maybe_get_priority_weight(tensordict)
        td_copy = tensordict.select(*self.value_network.in_keys, strict=False).detach()
        self.value_network(td_copy)
        if self._handed is not None:  # inside forward(): for the actor loss that follows
            self._handed.append(td_copy.get(self._encoding_key).detach())
        pred_val = td_copy.get(self.tensor_keys.state_action_value).squeeze(-1)
        target_value = self.value_estimator.value_estimate(
            tensordict, next_value=self.target_next_value(tensordict)
        ).squeeze(-1)
        loss_value = distance_loss(pred_val, target_value, loss_function=self.loss_function)
        td_error = (pred_val - target_value).pow(2).detach()
        tensordict.set(self.tensor_keys.priority, td_error, inplace=True)
        with torch.no_grad():  # TorchRL's diagnostics of the critic
            metadata = {
                "td_error": td_error,
                "pred_value": pred_val,
                "target_value": target_value,
                "pred_value_max": pred_val.max(),
                "target_value_max": target_value.max(),
            }
        return self._reduce_loss(loss_value, tensordict=tensordict, weights=weights), metadata

    def loss_actor(self, tensordict):
        weights = self._maybe_get_priority_weight(tensordict)
        td_copy = tensordict.select(
            *self.actor_in_keys, *self.value_exclusive_keys, strict=False
        ).detach()
        handed = self._handed.pop() if self._handed else None
        td_copy = self.actor_network(td_copy)
        if handed is None:  # called on its own: TorchRL's detached critic
            with self._cached_detached_value_params.to_module(
                self.value_network, preserve_module_state=False
            ):
                td_copy = self.value_network(td_copy)
        else:  # the critic loss's encoding of the same states, the head's weights detached
            td_copy.set(self._encoding_key, handed)
            td_copy = functional_call(self._value_head, self._detached_head, (td_copy,))
        loss_actor = -td_copy.get(self.tensor_keys.state_action_value).squeeze(-1)
        return self._reduce_loss(loss_actor, tensordict=tensordict, weights=weights), {}


@dataclass
class Objective:
    """A loss module, its target-network updater and how the training loop reads it.

    The actor loss has no gradient on the critic's weights (TorchRL's losses run the
    critic with detached weights there; so does :class:`DirectDDPGLoss`), so one
    ``backward()`` of the summed losses updates both networks correctly.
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
    loss = DirectDDPGLoss(actor, critic, loss_function="l2", delay_actor=True, delay_value=True)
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
