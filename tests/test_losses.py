"""The losses: TorchRL's DDPG loss as procrl builds and steps it, checked by hand."""

from __future__ import annotations

import warnings

import pytest
import torch
from torchrl.objectives import DDPGLoss, SoftUpdate

from conftest import compose_config
from procrl.config import Settings
from procrl.rl.agents import make_critic
from procrl.rl.data import transitions
from procrl.rl.losses import make_ddpg_loss, make_optimizers, make_td3_loss
from procrl.rl.pipeline import setup

GAMMA = 0.95  # algo/ddpg.yaml's


@pytest.fixture
def trained_setup(tmp_path):
    cfg = compose_config(tmp_path, "debug=smoke")
    s = setup(cfg, Settings.from_config(cfg))
    s.buffer.extend(transitions(next(iter(s.collector)), s.d_a, s.reward_scale))
    s.collector.shutdown()
    with torch.no_grad():  # targets apart from the trained networks, as after training
        for p in s.objective.loss.target_value_network_params.values(True, True):
            p.add_(0.01 * torch.randn_like(p))
    return s


def action_spec(s):
    """The actuator's action spec (the evaluator's env has the training env's plant)."""
    return s.evaluator.protocol_envs[0][0].action_spec_unbatched


def gradients(params: list[torch.Tensor]) -> list[torch.Tensor]:
    return [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in params]


def clear(params: list[torch.Tensor]) -> None:
    for p in params:
        p.grad = None


def assert_all_close(mine: list[torch.Tensor], theirs: list[torch.Tensor]) -> None:
    assert any(g.abs().sum() > 0 for g in theirs)  # a comparison of something
    for g, h in zip(mine, theirs, strict=True):
        torch.testing.assert_close(g, h, rtol=1e-5, atol=1e-7)


def test_the_ddpg_objective_is_torchrls_stock_loss(trained_setup):
    assert type(trained_setup.objective.loss) is DDPGLoss
    assert type(trained_setup.objective.target_updater) is SoftUpdate


def test_one_backward_of_the_summed_losses_gives_each_network_its_own_losss_gradient(
    trained_setup,
):
    """The actor loss has no gradient on the critic: the summed backward (what the
    training loop runs) gives the critic its loss's gradient and the actor its own."""
    s = trained_setup
    loss = s.objective.loss
    sample = s.buffer.sample()
    actor, critic = s.objective.actor_parameters(), s.objective.critic_parameters()
    everything = [*actor, *critic]

    clear(everything)
    out = loss(sample.clone())
    (out["loss_value"] + out["loss_actor"]).backward()
    summed_critic, summed_actor = gradients(critic), gradients(actor)

    clear(everything)
    loss(sample.clone())["loss_value"].backward()
    assert all(p.grad is None or not p.grad.any() for p in actor)  # the critic loss alone
    critic_alone = gradients(critic)
    clear(everything)
    loss(sample.clone())["loss_actor"].backward()
    assert all(p.grad is None or not p.grad.any() for p in critic)  # detached critic
    actor_alone = gradients(actor)

    assert out["loss_value"].item() > 0
    assert_all_close(summed_critic, critic_alone)
    assert_all_close(summed_actor, actor_alone)


def td0_target(loss, sample) -> torch.Tensor:
    """``r + gamma (1 - terminated) Q'(s', mu'(s'))`` by hand, the target networks'
    weights put into the modules with tensordict's public ``to_module``."""
    next_td = sample["next"].clone()
    with torch.no_grad():
        with loss.target_actor_network_params.to_module(loss.actor_network):
            loss.actor_network(next_td)
        with loss.target_value_network_params.to_module(loss.value_network):
            loss.value_network(next_td)
    q_next = next_td["state_action_value"].squeeze(-1)
    reward = sample["next", "reward"].squeeze(-1)
    terminated = sample["next", "terminated"].squeeze(-1).float()
    return reward + GAMMA * (1 - terminated) * q_next


def test_the_critic_loss_is_the_mean_squared_td0_error_against_the_targets(trained_setup):
    s = trained_setup
    loss = s.objective.loss
    sample = s.buffer.sample()
    out = loss(sample)
    torch.testing.assert_close(out["target_value"], td0_target(loss, sample))
    with torch.no_grad():
        q = loss.value_network(sample.clone())["state_action_value"].squeeze(-1)
    torch.testing.assert_close(out["pred_value"], q)
    squared = (out["pred_value"] - out["target_value"]).pow(2)
    assert out["loss_value"].item() == pytest.approx(squared.mean().item(), rel=1e-5)
    # the squared TD error is written back, as a prioritised buffer would read it
    td_error = sample["td_error"]
    assert td_error.shape == sample.shape and not td_error.requires_grad
    assert td_error.mean().item() == pytest.approx(out["loss_value"].item(), rel=1e-5)


def test_targets_follow_soft_updates_and_checkpoint_loads(trained_setup):
    s = trained_setup
    loss = s.objective.loss
    updater = s.objective.target_updater
    sample = s.buffer.sample()

    def target() -> torch.Tensor:
        return loss(sample.clone())["target_value"].detach()

    before = target()
    with torch.no_grad():  # the trained critic moves, then the targets follow it
        for p in s.objective.critic_parameters():
            p.add_(0.05 * torch.randn_like(p))
    targets = [p.clone() for p in loss.target_value_network_params.values(True, True)]
    sources = [p.detach().clone() for p in loss.value_network_params.values(True, True)]
    updater.step()
    tau = 0.005  # algo/ddpg.yaml's
    for old, source, new in zip(
        targets, sources, loss.target_value_network_params.values(True, True), strict=True
    ):
        torch.testing.assert_close(new, (1 - tau) * old + tau * source)
    stepped = target()
    assert not torch.allclose(stepped, before)
    torch.testing.assert_close(stepped, td0_target(loss, sample))

    state = {k: v.clone() for k, v in loss.state_dict().items()}
    with torch.no_grad():  # a resume: the checkpoint's targets replace the current ones
        for p in loss.target_value_network_params.values(True, True):
            p.add_(0.1 * torch.randn_like(p))
    assert not torch.allclose(target(), stepped)
    loss.load_state_dict(state)
    torch.testing.assert_close(target(), stepped)


def test_building_the_ddpg_loss_and_one_loss_call_raise_no_warning(trained_setup):
    """The SoftUpdate is attached before any target is read: TorchRL's "No target
    network updater" warning never fires."""
    s = trained_setup
    actor = s.objective.loss.actor_network
    critic = make_critic(s.evaluator.spec, s.evaluator.dims)
    sample = s.buffer.sample()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        objective = make_ddpg_loss(actor, critic, action_spec(s))
        out = objective.loss(sample)
    assert torch.isfinite(out["loss_value"]) and torch.isfinite(out["loss_actor"])


@pytest.mark.parametrize(
    ("build", "kwargs", "message"),
    [
        (make_ddpg_loss, dict(gamma=1.0), r"algo\.loss\.gamma"),
        (make_ddpg_loss, dict(gamma=0.0), r"algo\.loss\.gamma"),
        (make_ddpg_loss, dict(tau=0.0), r"algo\.loss\.tau"),
        (make_ddpg_loss, dict(tau=1.5), r"algo\.loss\.tau"),
        (make_td3_loss, dict(tau=0.0), r"algo\.loss\.tau"),
        (make_td3_loss, dict(policy_delay=0), r"algo\.loss\.policy_delay"),
    ],
)
def test_bad_loss_settings_are_refused_naming_the_field(trained_setup, build, kwargs, message):
    s = trained_setup
    actor = s.objective.loss.actor_network
    critic = make_critic(s.evaluator.spec, s.evaluator.dims)
    with pytest.raises(ValueError, match=message):
        build(actor, critic, action_spec(s), **kwargs)


def test_optimizers_are_adam_per_network_at_constant_learning_rates(trained_setup):
    s = trained_setup
    optim = make_optimizers(s.objective, lr_actor=1e-4, lr_critic=2e-3)
    assert isinstance(optim.actor, torch.optim.Adam) and isinstance(optim.critic, torch.optim.Adam)
    for optimizer, params, lr in (
        (optim.actor, s.objective.actor_parameters(), 1e-4),
        (optim.critic, s.objective.critic_parameters(), 2e-3),
    ):
        (group,) = optimizer.param_groups
        assert [id(p) for p in group["params"]] == [id(p) for p in params]
        assert group["lr"] == lr
    for _ in range(3):  # no schedule: the rates stay where they were set
        out = s.objective.loss(s.buffer.sample())
        optim.actor.zero_grad()
        optim.critic.zero_grad()
        (out["loss_value"] + out["loss_actor"]).backward()
        optim.actor.step()
        optim.critic.step()
    assert optim.actor.param_groups[0]["lr"] == 1e-4
    assert optim.critic.param_groups[0]["lr"] == 2e-3
