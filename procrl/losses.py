"""Objectives: TorchRL's DDPG and TD3 losses with TD(0) targets and soft target updates."""

from __future__ import annotations

import math
from copy import deepcopy
from dataclasses import dataclass, field

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import TensorSpec
from torchrl.envs.utils import step_mdp
from torchrl.objectives import DDPGLoss, LossModule, SoftUpdate, TD3Loss, ValueEstimators
from torchrl.objectives.utils import distance_loss

from procrl.agents import actuator_span


class FusedSoftUpdate(SoftUpdate):
    """TorchRL's ``SoftUpdate`` (same targets, same state dict) with one fused step.

    ``SoftUpdate.step`` looks every target up by key in a TensorDict and lerps it alone:
    about 9 % of an LSTM-64 update here (``benchmarks/update_throughput.py``). The pairs
    never change after ``init_``, so they are collected once and moved by a single
    ``torch._foreach_lerp_``.
    """

    def init_(self) -> None:
        super().init_()  # pairs each trained tensor with its target (SoftUpdate's filter)
        sources = self._sources.flatten_keys()
        targets = self._targets.flatten_keys()
        keys = list(sources.keys())
        self._source_data = [sources[k].data for k in keys]
        self._target_data = [targets["target_" + k].data for k in keys]

    def step(self) -> None:
        torch._foreach_lerp_(self._target_data, self._source_data, 1 - self.eps)


class DirectDDPGLoss(DDPGLoss):
    """TorchRL's ``DDPGLoss`` (same targets, losses, keys and state dict) calling the
    trained networks directly instead of through a parameter swap.

    ``DDPGLoss`` calls every network functionally: each call swaps a parameter set into
    the module and back (``TensorDictParams.to_module``). For the trained parameters the
    modules already hold exactly those tensors (checked at construction), so those swaps
    are pure overhead. Swaps were 11 % of an LSTM-150 update here (cProfile); without
    these three (trained critic, trained actor, detached critic in the actor loss) they
    are ~5 %, and procrl's update went from 0.77 to 0.88 of plain torch's rate
    (``benchmarks/update_throughput.py``).

    The target networks are swapped in by TorchRL's value estimator at every update
    (another ~5 % of the step). Here they are a private copy of the actor-critic whose
    parameters share storage with the loss's target parameters, tied once: the soft
    update's in-place lerp and ``load_state_dict`` (which copies in place) move both; a
    ``.to(device)`` of the loss would not (procrl trains on the CPU and never moves it).
    Its next-state value goes to TorchRL's TD(0) estimator as ``next_value``, so the
    target formula stays TorchRL's.

    The actor loss therefore reaches the critic's weights through the graph (TorchRL's
    uses a detached copy): its backward pass must be restricted to the actor's
    parameters, as ``procrl.train.update`` does (``inputs=``).

    With a two-stage critic (``procrl.agents.make_critic``: a state stage that does not
    read the action, then the value head) ``forward`` hands the critic loss's state
    encoding, detached, to the actor loss, which runs only the head on
    ``(s_t, mu(s_t))``: the encoding does not depend on the actor, so its gradient is
    unchanged, and the update makes one RNN pass fewer. The hand-on lives only inside
    one ``forward`` call (both losses, same weights); ``loss_value`` and ``loss_actor``
    called on their own encode for themselves.
    """

    def __init__(self, *args, hand_on: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        for name in ("actor_network", "value_network"):
            held = {id(p) for p in getattr(self, name).parameters()}
            params = getattr(self, name + "_params").flatten_keys().values()
            if not all(id(p) in held for p in params):  # a torchrl that no longer shares them
                raise RuntimeError(f"DDPGLoss.{name} does not hold its own parameters")
        target = deepcopy(self.actor_critic).requires_grad_(False)
        slots = dict(target.named_parameters()) | dict(target.named_buffers())
        for key, tensor in self._cached_target_params.flatten_keys(".").items():
            if key not in slots:  # a torchrl whose target layout no longer matches the module
                raise RuntimeError(f"DDPGLoss target parameter {key!r} has no module slot")
            slots[key].data = tensor.data
        self.__dict__["_target_actor_critic"] = target  # not a submodule: no state-dict keys
        stages = (
            list(self.value_network.module)
            if isinstance(self.value_network, TensorDictSequential)
            else []
        )
        two_stage = (
            len(stages) == 2
            and not set(self.actor_network.out_keys) & set(stages[0].in_keys)
            and len(stages[0].out_keys) == 1
        )
        # ``hand_on``: whether forward() hands the encoding on (off: the step before, for
        # benchmarks/update_throughput.py); the head is value_network's own, not a submodule
        self.hand_on = hand_on and two_stage
        self.__dict__["_value_head"] = stages[1] if two_stage else None
        self._encoding_key = stages[0].out_keys[0] if two_stage else None
        self._handed: list | None = None  # [] within one forward() call, else None

    def forward(self, tensordict):
        """TorchRL's ``DDPGLoss.forward`` (critic loss, then actor loss, on one batch),
        the critic loss's state encoding handed to the actor loss within this call only."""
        self._handed = [] if self.hand_on else None
        try:
            return super().forward(tensordict)
        finally:
            self._handed = None

    def target_next_value(self, tensordict) -> torch.Tensor:
        """Q'(s', mu'(s')) from the tied target copy (what the estimator would swap in)."""
        next_td = step_mdp(tensordict.select("next", strict=False), keep_other=False)
        with torch.no_grad():
            self._target_actor_critic(next_td)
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
        metadata = {"td_error": td_error}
        return self._reduce_loss(loss_value, tensordict=tensordict, weights=weights), metadata

    def loss_actor(self, tensordict):
        weights = self._maybe_get_priority_weight(tensordict)
        td_copy = tensordict.select(
            *self.actor_in_keys, *self.value_exclusive_keys, strict=False
        ).detach()
        handed = self._handed.pop() if self._handed else None
        td_copy = self.actor_network(td_copy)
        if handed is None:
            td_copy = self.value_network(td_copy)
        else:  # the critic loss's encoding of the same states, with the same weights
            td_copy = self._value_head(td_copy.set(self._encoding_key, handed))
        loss_actor = -td_copy.get(self.tensor_keys.state_action_value).squeeze(-1)
        return self._reduce_loss(loss_actor, tensordict=tensordict, weights=weights), {}


@dataclass
class Objective:
    """A loss module, its target-network updater and how the training loop reads it."""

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
    loss_function: str = "l2",
) -> Objective:
    """DDPG (the paper's deterministic actor-critic) with target actor and critic.

    ``tau`` is the Polyak rate of the targets: ``theta' <- (1 - tau) theta' + tau theta``.
    """
    _check(gamma, tau)
    loss = DirectDDPGLoss(
        actor, critic, loss_function=loss_function, delay_actor=True, delay_value=True
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return Objective(loss, FusedSoftUpdate(loss, tau=tau), critic_loss_key="loss_value")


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
    loss_function: str = "l2",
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
        loss_function=loss_function,
        deactivate_vmap=True,  # nn.LSTM does not support vmap over the Q ensemble
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return Objective(
        loss,
        FusedSoftUpdate(loss, tau=tau),
        critic_loss_key="loss_qvalue",
        policy_delay=policy_delay,
    )


@dataclass
class Optimizers:
    """Adam for actor and critic, with learning rates annealed over the run's updates."""

    actor: torch.optim.Optimizer
    critic: torch.optim.Optimizer
    schedules: list[torch.optim.lr_scheduler.LRScheduler]

    def step_schedules(self) -> None:
        for schedule in self.schedules:
            schedule.step()


def make_optimizers(
    objective: Objective,
    *,
    lr_actor: float,
    lr_critic: float,
    total_updates: int,
    final_lr_fraction: float = 1.0,
) -> Optimizers:
    """Adam per network; the learning rates follow a half cosine from ``lr`` to
    ``final_lr_fraction * lr`` over ``total_updates`` (1.0: constant). A smaller step
    late in training lets the actor settle on the exact steady-state input."""
    for name, value in (("lr_actor", lr_actor), ("lr_critic", lr_critic)):
        if not value > 0:
            raise ValueError(f"algo.{name} must be > 0, got {value}")
    if not 0 < final_lr_fraction <= 1:
        raise ValueError(f"algo.final_lr_fraction must be in (0, 1], got {final_lr_fraction}")
    horizon = max(total_updates, 1)

    def factor(update: int) -> float:
        progress = min(update / horizon, 1.0)
        return final_lr_fraction + (1 - final_lr_fraction) * 0.5 * (
            1 + math.cos(math.pi * progress)
        )

    # fused: one kernel per step for all tensors. torch's default on the CPU is a
    # per-tensor loop: 1.85 ms a step for both LSTM-150 networks here, foreach 1.65 ms,
    # fused 0.6 ms (a 500-step timing loop): the update runs 1.17× as fast as with foreach.
    actor = torch.optim.Adam(objective.actor_parameters(), lr=lr_actor, fused=True)
    critic = torch.optim.Adam(objective.critic_parameters(), lr=lr_critic, fused=True)
    schedules = [torch.optim.lr_scheduler.LambdaLR(o, factor) for o in (actor, critic)]
    return Optimizers(actor, critic, schedules)
