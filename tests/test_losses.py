"""The losses: procrl's swap-free DDPG loss against TorchRL's own, to the gradient."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from torchrl.modules import ValueOperator
from torchrl.objectives import DDPGLoss, SoftUpdate, ValueEstimators

from procrl.data import transitions
from procrl.losses import DirectDDPGLoss
from procrl.train import setup
from procrl.transforms import policy_keys

CONF = Path(__file__).resolve().parents[1] / "conf"


@pytest.fixture
def trained_setup(tmp_path):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=[f"run_dir={tmp_path}", "debug=smoke"])
    s = setup(cfg)
    s.buffer.extend(transitions(next(iter(s.collector)), s.d_a, cfg.algo.reward_scale))
    s.collector.shutdown()
    with torch.no_grad():  # targets apart from the trained networks, as after training
        for p in s.objective.loss.target_value_network_params.values(True, True):
            p.add_(0.01 * torch.randn_like(p))
    return s


def reference_loss(direct: DirectDDPGLoss, gamma: float) -> DDPGLoss:
    """TorchRL's DDPGLoss on the same networks, with the same target weights."""
    ref = DDPGLoss(direct.actor_network, direct.value_network, delay_actor=True, delay_value=True)
    ref.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    SoftUpdate(ref, tau=0.005)  # never stepped here; TorchRL warns about targets without one
    for name in ("target_actor_network_params", "target_value_network_params"):
        getattr(ref, name).data.update_(getattr(direct, name).data)
    return ref


def gradients(params: list[torch.Tensor]) -> list[torch.Tensor]:
    return [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in params]


def test_direct_ddpg_loss_matches_torchrls_losses_and_gradients(trained_setup):
    s = trained_setup
    direct = s.objective.loss
    assert isinstance(direct, DirectDDPGLoss)
    ref = reference_loss(direct, gamma=0.95)
    sample = s.buffer.sample()
    sample["priority_weight"] = torch.rand(sample.shape)  # as prioritized replay writes
    actor, critic = s.objective.actor_parameters(), s.objective.critic_parameters()

    results = {}
    for name, loss in (("direct", direct), ("torchrl", ref)):
        for p in (*actor, *critic):
            p.grad = None
        out = loss(sample.clone())
        out["loss_value"].backward()
        critic_grad = gradients(critic)
        # what procrl.train.update does: the actor's backward stops at its parameters
        out["loss_actor"].backward(inputs=actor)
        assert all(torch.equal(g, p.grad) for g, p in zip(critic_grad, critic, strict=True))
        results[name] = (out["loss_value"], out["loss_actor"], critic_grad, gradients(actor))

    (dv, da, dc, dg), (rv, ra, rc, rg) = results["direct"], results["torchrl"]
    assert dv.item() == pytest.approx(rv.item(), rel=1e-6) and dv.item() > 0
    assert da.item() == pytest.approx(ra.item(), rel=1e-6)
    for mine, theirs in ((dc, rc), (dg, rg)):
        assert any(g.abs().sum() > 0 for g in theirs)
        for g, h in zip(mine, theirs, strict=True):
            torch.testing.assert_close(g, h, rtol=1e-5, atol=1e-7)


def encoder_calls(loss: DirectDDPGLoss) -> tuple[list, object]:
    calls: list = []
    encoder = loss.value_network.module[0].module
    return calls, encoder.register_forward_hook(lambda *_: calls.append(1))


def test_the_critic_encodes_a_batch_once_for_both_losses(trained_setup):
    """forward() hands the critic loss's state encoding to the actor loss (one RNN pass
    fewer); the sample is left as it was, and the losses alone encode for themselves."""
    loss = trained_setup.objective.loss
    sample = trained_setup.buffer.sample()
    keys = set(sample.keys(True, True))
    calls, hook = encoder_calls(loss)
    try:
        out = loss(sample)
        assert len(calls) == 1
        assert set(sample.keys(True, True)) - keys == {"td_error"}  # no encoding left behind
        alone, _ = loss.loss_actor(sample)
        assert len(calls) == 2
        loss.hand_on = False
        off = loss(sample)
        assert len(calls) == 4
    finally:
        hook.remove()
        loss.hand_on = True
    for value in (alone, off["loss_actor"]):
        assert value.item() == pytest.approx(out["loss_actor"].item(), rel=1e-6)
    assert off["loss_value"].item() == pytest.approx(out["loss_value"].item(), rel=1e-6)


def test_direct_ddpg_loss_takes_a_one_stage_critic_too(trained_setup):
    """Any TorchRL critic works (without the hand-on): the same losses as DDPGLoss."""
    s = trained_setup
    two_stage = s.objective.loss.value_network
    critic = s.evaluator.spec.make_critic(s.evaluator.dims)  # the wrapper's own forward
    critic.state_encoder.load_state_dict(two_stage.module[0].module.state_dict())
    critic.value_head.load_state_dict(two_stage.module[1].module.state_dict())
    one_stage = ValueOperator(critic, in_keys=["action", *policy_keys(s.d_a)])
    sample = s.buffer.sample()
    q = [net(sample.clone())["state_action_value"] for net in (one_stage, two_stage)]
    torch.testing.assert_close(q[0], q[1])
    actor = s.objective.loss.actor_network
    direct = DirectDDPGLoss(actor, one_stage, delay_actor=True, delay_value=True)
    direct.make_value_estimator(ValueEstimators.TD0, gamma=0.95)
    assert not direct.hand_on
    ref = reference_loss(direct, gamma=0.95)  # DDPGLoss on the one-stage critic and targets
    mine, theirs = direct(sample.clone()), ref(sample.clone())
    for key in ("loss_actor", "loss_value"):
        assert mine[key].item() == pytest.approx(theirs[key].item(), rel=1e-6), key


def test_direct_ddpg_loss_writes_the_td_error_that_prioritized_replay_reads(trained_setup):
    s = trained_setup
    sample = s.buffer.sample()
    out = s.objective.loss(sample)
    td_error = sample["td_error"]
    assert td_error.shape == sample.shape and not td_error.requires_grad
    assert td_error.mean().item() == pytest.approx(out["loss_value"].item(), rel=1e-5)


def td0_target(loss, sample, gamma: float) -> torch.Tensor:
    """r + gamma (1 - terminated) Q'(s', mu'(s')) with TorchRL's own target swap."""
    return loss.value_estimator.value_estimate(
        sample.clone(), target_params=loss._cached_target_params
    ).squeeze(-1)


def test_direct_targets_follow_soft_updates_and_checkpoint_loads(trained_setup):
    s = trained_setup
    loss, gamma = s.objective.loss, 0.95
    sample = s.buffer.sample()

    def direct_target() -> torch.Tensor:
        return loss.value_estimator.value_estimate(
            sample.clone(), next_value=loss.target_next_value(sample.clone())
        ).squeeze(-1)

    before = direct_target()
    torch.testing.assert_close(before, td0_target(loss, sample, gamma))
    with torch.no_grad():  # the trained critic moves, then the targets follow it
        for p in s.objective.critic_parameters():
            p.add_(0.05 * torch.randn_like(p))
    s.objective.target_updater.step()
    stepped = direct_target()
    assert not torch.allclose(stepped, before)
    torch.testing.assert_close(stepped, td0_target(loss, sample, gamma))

    state = {k: v.clone() for k, v in loss.state_dict().items()}
    with torch.no_grad():  # a resume: the checkpoint's targets replace the current ones
        for p in loss.target_value_network_params.values(True, True):
            p.add_(0.1 * torch.randn_like(p))
    assert not torch.allclose(direct_target(), stepped)
    loss.load_state_dict(state)
    torch.testing.assert_close(direct_target(), stepped)
