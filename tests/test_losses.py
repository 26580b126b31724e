"""The losses: procrl's swap-free DDPG loss against TorchRL's own, to the gradient."""

from __future__ import annotations

import warnings

import pytest
import torch
from torchrl.modules import ValueOperator
from torchrl.objectives import DDPGLoss, SoftUpdate, ValueEstimators

from conftest import compose_config
from procrl.config import Settings
from procrl.plant.transforms import policy_keys
from procrl.rl.agents import make_critic
from procrl.rl.data import transitions
from procrl.rl.losses import DirectDDPGLoss, make_ddpg_loss, make_optimizers, make_td3_loss
from procrl.rl.pipeline import setup

GAMMA = 0.95  # algo/ddpg.yaml's


@pytest.fixture
def trained_setup(tmp_path):
    cfg = compose_config(tmp_path, "debug=smoke")
    s = setup(cfg, Settings.from_config(cfg))
    s.buffer.extend(transitions(next(iter(s.collector)), s.d_a, cfg.algo.reward_scale))
    s.collector.shutdown()
    with torch.no_grad():  # targets apart from the trained networks, as after training
        for p in s.objective.loss.target_value_network_params.values(True, True):
            p.add_(0.01 * torch.randn_like(p))
    return s


def reference_loss(direct: DirectDDPGLoss, gamma: float = GAMMA) -> DDPGLoss:
    """TorchRL's DDPGLoss on the same networks, with the same target weights."""
    ref = DDPGLoss(direct.actor_network, direct.value_network, delay_actor=True, delay_value=True)
    ref.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    SoftUpdate(ref, tau=0.005)  # never stepped here; TorchRL warns about targets without one
    for name in ("target_actor_network_params", "target_value_network_params"):
        getattr(ref, name).data.update_(getattr(direct, name).data)
    return ref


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


def test_one_backward_of_the_summed_losses_gives_each_network_torchrls_own_gradient(
    trained_setup,
):
    """The actor loss has no gradient on the critic: the summed backward gives the critic
    exactly DDPGLoss's critic-loss gradient and the actor exactly its actor-loss one."""
    s = trained_setup
    direct = s.objective.loss
    assert isinstance(direct, DirectDDPGLoss)
    ref = reference_loss(direct)
    sample = s.buffer.sample()
    actor, critic = s.objective.actor_parameters(), s.objective.critic_parameters()
    everything = [*actor, *critic]

    clear(everything)
    out = direct(sample.clone())
    (out["loss_value"] + out["loss_actor"]).backward()
    summed_critic, summed_actor = gradients(critic), gradients(actor)

    clear(everything)
    theirs = ref(sample.clone())
    theirs["loss_value"].backward()
    assert all(p.grad is None or not p.grad.any() for p in actor)  # the critic loss alone
    ref_critic = gradients(critic)
    clear(everything)
    ref(sample.clone())["loss_actor"].backward()
    assert all(p.grad is None or not p.grad.any() for p in critic)  # detached critic
    ref_actor = gradients(actor)

    assert out["loss_value"].item() == pytest.approx(theirs["loss_value"].item(), rel=1e-6)
    assert out["loss_value"].item() > 0
    assert out["loss_actor"].item() == pytest.approx(theirs["loss_actor"].item(), rel=1e-6)
    assert_all_close(summed_critic, ref_critic)
    assert_all_close(summed_actor, ref_actor)


def test_the_actor_loss_alone_leaves_the_critic_without_gradient(trained_setup):
    s = trained_setup
    actor, critic = s.objective.actor_parameters(), s.objective.critic_parameters()
    loss = s.objective.loss
    sample = s.buffer.sample()
    within_forward = loss(sample.clone())["loss_actor"]  # on the handed-on encoding
    on_its_own, _ = loss.loss_actor(sample.clone())  # encodes for itself
    for name, actor_loss in (("forward", within_forward), ("loss_actor", on_its_own)):
        clear([*actor, *critic])
        actor_loss.backward()
        assert all(p.grad is None for p in critic), name
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in actor), name


def test_direct_ddpg_loss_reports_torchrls_critic_diagnostics(trained_setup):
    s = trained_setup
    direct = s.objective.loss
    sample = s.buffer.sample()
    mine, theirs = direct(sample.clone()), reference_loss(direct)(sample.clone())
    keys = ("pred_value", "target_value", "pred_value_max", "target_value_max")
    for key in keys:
        assert key in theirs.keys(), key  # noqa: SIM118 (a TensorDict, not a dict)
        torch.testing.assert_close(mine[key], theirs[key], rtol=1e-5, atol=1e-6)
    assert mine["pred_value"].shape == sample.shape
    assert mine["pred_value_max"] == mine["pred_value"].max()
    assert mine["target_value_max"] == mine["target_value"].max()
    # the loss is the mean squared difference of the two (l2)
    squared = (mine["pred_value"] - mine["target_value"]).pow(2).mean()
    assert mine["loss_value"].item() == pytest.approx(squared.item(), rel=1e-5)


def encoder_calls(loss: DirectDDPGLoss) -> tuple[list, object]:
    calls: list = []
    encoder = loss.value_network.module[0].module
    return calls, encoder.register_forward_hook(lambda *_: calls.append(1))


def test_the_critic_encodes_a_batch_once_for_both_losses(trained_setup):
    """forward() hands the critic loss's state encoding to the actor loss (one RNN pass
    fewer); the sample is left as it was, and the actor loss alone encodes for itself."""
    loss = trained_setup.objective.loss
    loss(trained_setup.buffer.sample())  # ties the target copy (a deepcopy would copy the hook)
    sample = trained_setup.buffer.sample()
    keys = set(sample.keys(True, True))
    calls, hook = encoder_calls(loss)
    try:
        out = loss(sample)
        assert len(calls) == 1
        assert set(sample.keys(True, True)) - keys == {"td_error"}  # no encoding left behind
        alone, _ = loss.loss_actor(sample)
        assert len(calls) == 2
    finally:
        hook.remove()
    assert alone.item() == pytest.approx(out["loss_actor"].item(), rel=1e-6)


def test_direct_ddpg_loss_refuses_a_one_stage_critic(trained_setup):
    s = trained_setup
    critic = s.evaluator.spec.make_critic(s.evaluator.dims)  # the wrapper's own forward
    one_stage = ValueOperator(critic, in_keys=["action", *policy_keys(s.d_a)])
    actor = s.objective.loss.actor_network
    with pytest.raises(ValueError, match="two-stage critic"):
        DirectDDPGLoss(actor, one_stage, delay_actor=True, delay_value=True)
    # the two-stage critic of the same network is accepted
    two_stage = make_critic(s.evaluator.spec, s.evaluator.dims)
    assert isinstance(DirectDDPGLoss(actor, two_stage, delay_actor=True), DirectDDPGLoss)


def test_direct_ddpg_loss_writes_the_squared_td_error_whose_mean_is_the_critic_loss(
    trained_setup,
):
    s = trained_setup
    sample = s.buffer.sample()
    out = s.objective.loss(sample)
    td_error = sample["td_error"]
    assert td_error.shape == sample.shape and not td_error.requires_grad
    assert td_error.mean().item() == pytest.approx(out["loss_value"].item(), rel=1e-5)


def td0_target(loss, sample) -> torch.Tensor:
    """r + gamma (1 - terminated) Q'(s', mu'(s')) with TorchRL's own target swap."""
    return loss.value_estimator.value_estimate(
        sample.clone(), target_params=loss._cached_target_params
    ).squeeze(-1)


def test_direct_targets_follow_soft_updates_and_checkpoint_loads(trained_setup):
    s = trained_setup
    loss = s.objective.loss
    updater = s.objective.target_updater
    assert type(updater) is SoftUpdate  # TorchRL's stock updater
    sample = s.buffer.sample()

    def direct_target() -> torch.Tensor:
        return loss.value_estimator.value_estimate(
            sample.clone(), next_value=loss.target_next_value(sample.clone())
        ).squeeze(-1)

    before = direct_target()
    torch.testing.assert_close(before, td0_target(loss, sample))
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
    stepped = direct_target()
    assert not torch.allclose(stepped, before)
    torch.testing.assert_close(stepped, td0_target(loss, sample))

    state = {k: v.clone() for k, v in loss.state_dict().items()}
    with torch.no_grad():  # a resume: the checkpoint's targets replace the current ones
        for p in loss.target_value_network_params.values(True, True):
            p.add_(0.1 * torch.randn_like(p))
    assert not torch.allclose(direct_target(), stepped)
    loss.load_state_dict(state)
    torch.testing.assert_close(direct_target(), stepped)


def test_building_the_ddpg_loss_and_one_loss_call_raise_no_warning(trained_setup):
    """The target tie is built at the first target evaluation, after the SoftUpdate is
    attached: TorchRL's "No target network updater" warning never fires."""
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
