"""Actor and critic networks: output shapes, actuator bounds, options."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torchrl.modules import MLP

from procrl.rl.networks import ACTIVATIONS, Dims, NetworkSpec

SPECS = [
    NetworkSpec(kind="recurrent", cell="lstm", hidden_size=12),
    NetworkSpec(
        kind="recurrent",
        cell="gru",
        hidden_size=12,
        num_layers=2,
        activation="tanh",
    ),
    NetworkSpec(kind="mlp", hidden_size=12, num_layers=2, activation="elu"),
]


ACTORS = ["absolute", "velocity"]


def with_actor(spec: NetworkSpec, actor: str) -> NetworkSpec:
    return dataclasses.replace(spec, actor=actor)


def dims(d_a: int) -> Dims:
    return Dims(window=3, n_features=2, d_a=d_a, n_u=1, u_min=-10.0, u_max=30.0, y_scale=5.0)


def inputs(batch: tuple[int, ...], d_a: int, scale: float = 1.0) -> list[torch.Tensor]:
    window = scale * torch.randn(*batch, 3, 2)
    return [window, scale * torch.randn(*batch, d_a, 1)] if d_a else [window]


@pytest.mark.parametrize("spec", SPECS, ids=["lstm", "gru2", "mlp"])
# the velocity actor needs u_{t-1} in the state (d_a >= 1); the paper's works without it
@pytest.mark.parametrize(("actor", "d_a"), [("absolute", 0), ("absolute", 2), ("velocity", 2)])
@pytest.mark.parametrize("batch", [(7,), (4, 5)])
def test_actor_and_critic_shapes(spec, actor, d_a, batch):
    spec = with_actor(spec, actor)
    actor, critic = spec.make_actor(dims(d_a)), spec.make_critic(dims(d_a))
    x = inputs(batch, d_a)
    u = actor(*x)
    assert u.shape == (*batch, 1)
    assert critic(u, *x).shape == (*batch, 1)


@pytest.mark.parametrize("spec", SPECS, ids=["lstm", "gru2", "mlp"])
@pytest.mark.parametrize("actor", ACTORS)
def test_actor_output_stays_within_the_actuator_limits_for_extreme_inputs(spec, actor):
    torch.manual_seed(0)  # unseeded, a rare draw saturated every output at one end
    actor = with_actor(spec, actor).make_actor(dims(2))
    with torch.no_grad():
        # large weights drive tanh (absolute) or the gains (velocity, the sum then
        # clipped) into saturation
        for layer in actor.modules():
            if isinstance(layer, torch.nn.Linear):
                layer.weight.mul_(50)
        u = actor(*inputs((500,), 2, scale=100.0))
    assert u.min() >= -10.0 and u.max() <= 30.0
    assert u.min() < -9.0 and u.max() > 29.0  # both ends are reachable


@pytest.mark.parametrize("actor", ACTORS)
def test_past_inputs_reach_the_actor_and_the_critic(actor):
    spec = with_actor(SPECS[0], actor)
    actor, critic = spec.make_actor(dims(2)), spec.make_critic(dims(2))
    window, history = inputs((3,), 2)
    other = history + 5.0
    assert not torch.allclose(actor(window, history), actor(window, other))
    action = torch.zeros(3, 1)
    assert not torch.allclose(critic(action, window, history), critic(action, window, other))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(hidden_size=0), "network.hidden_size"),
        (dict(hidden_size=-3), "network.hidden_size"),
        (dict(num_layers=0), "network.num_layers"),
        (dict(cell="rnn"), "network.cell"),
        (dict(kind="transformer"), "network.kind"),
        (dict(activation="gelu2"), "network.activation"),
        (dict(num_layers=True), "network.num_layers"),
        (dict(actor="incremental"), "network.actor"),
    ],
)
def test_bad_network_spec_is_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        NetworkSpec(**kwargs)


def test_the_recurrent_critic_has_one_feed_forward_layer_between_the_rnn_state_and_q():
    """As in the paper: the RNN's final state with the scaled action and past inputs
    (``hidden_size + (d_a + 1) n_u``) → ``hidden_size`` units with the activation → ``Q``,
    whatever the number of stacked RNN layers."""
    linear = torch.nn.Linear
    for num_layers, activation, act in ((1, "relu", torch.nn.ReLU), (2, "tanh", torch.nn.Tanh)):
        spec = NetworkSpec(hidden_size=12, num_layers=num_layers, activation=activation)
        net = spec.make_critic(dims(2)).value_head.net
        sizes = [(m.in_features, m.out_features) for m in net if isinstance(m, linear)]
        assert sizes == [(12 + 3, 12), (12, 1)]
        assert sum(isinstance(m, act) for m in net) == 1
        assert sorted(net.state_dict()) == ["0.bias", "0.weight", "2.bias", "2.weight"]


@pytest.mark.parametrize(("num_layers", "activation"), [(1, "relu"), (2, "elu"), (3, "tanh")])
def test_torchrls_mlp_builds_the_feed_forward_layers_to_the_last_bit(num_layers, activation):
    """The same keys and, from the same seed, the same weights and outputs as torchrl's
    ``MLP``, so that the hand-built one is kept only for the import it spares."""
    spec = NetworkSpec(kind="mlp", hidden_size=12, num_layers=num_layers, activation=activation)
    torch.manual_seed(3)
    ours = spec.make_actor(dims(2)).net
    torch.manual_seed(3)
    theirs = MLP(
        in_features=3 * 2 + 2,
        out_features=1,
        depth=num_layers,
        num_cells=12,
        activation_class=ACTIVATIONS[activation],
    )
    assert list(ours.state_dict()) == list(theirs.state_dict())
    assert all(torch.equal(v, theirs.state_dict()[k]) for k, v in ours.state_dict().items())
    features = torch.randn(5, 8)
    assert torch.equal(ours(features), theirs(features))


@pytest.mark.slow
def test_a_controller_and_its_networks_import_no_torchrl():
    code = (
        "import sys, procrl.rl.controller; "
        "assert 'torchrl' not in sys.modules and 'tensordict' not in sys.modules"
    )
    root = Path(__file__).resolve().parents[1]
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=root
    )
    assert result.returncode == 0, result.stderr


def test_the_default_actor_is_the_papers_and_its_window_repeats_the_first_sample():
    assert NetworkSpec().actor == "absolute" and NetworkSpec().window_padding == "same"
    assert NetworkSpec(actor="velocity").window_padding == "rest"
    assert NetworkSpec(actor="absolute").window_padding == "same"  # the paper's


@pytest.mark.parametrize("spec", SPECS, ids=["lstm", "gru2", "mlp"])
def test_a_fresh_velocity_actor_is_a_pi_step_with_the_initial_gains(spec):
    """u_t = u_{t-1} + k_i e_t + k_p (e_t - e_{t-1}), k_i = 0.05 and k_p = 0.25 actuator
    spans per set-point scale (here 40 / 5 = 8) once the last layer's weights are zero;
    start_from_pi moves both gains to the ones given."""
    net = with_actor(spec, "velocity").make_actor(dims(2))
    last = [m for m in net.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
    window = torch.tensor([[[1.0, 0.5], [1.5, 0.25], [1.8, -0.25]]])  # (y, e), e_t = -0.25
    history = torch.tensor([[[4.0], [6.0]]])  # u_{t-2}, u_{t-1}
    e, de = -0.25, -0.5

    def expected(k_p: float, k_i: float) -> float:
        return 6.0 + k_i * e + k_p * de

    with torch.no_grad():
        assert net(window, history).item() == pytest.approx(expected(0.25 * 8, 0.05 * 8), rel=1e-5)
        net.start_from_pi(3.5, 0.55)  # (k_p, k_i)
        assert net(window, history).item() == pytest.approx(expected(3.5, 0.55), rel=1e-5)
