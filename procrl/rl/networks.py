"""Actor and critic networks over the eq. 9 window: the paper's RNNs and an MLP ablation.

Every network reads the ``(y, sp - y)`` window ``[*, d_y + 1, 2 n_y]`` (oldest first)
and, when ``d_a > 0``, the past inputs ``[*, d_a, n_u]``.

How the past inputs reach the networks: they do not share the window's time axis
(``d_a`` need not equal ``d_y + 1``, and ``u_{t-k}`` is not measured at the same
instant as ``y_{t-k}``), so they are not fed to the RNN as a third feature. They are
scaled to ``[-1, 1]`` by the actuator range and concatenated to the RNN's final hidden
state: in the actor just before the affine output layer, in the critic beside the
scaled action before its feed-forward layer. For the paper plant the state
``(y_t, u_{t-1}, u_{t-2})`` is exactly Markov, so without them the policy could not
know the inputs already on their way through the 3-sample delay.

What the actor's last layer means (``network.actor``):

- ``absolute`` (the paper's, the default): ``u_t = tanh(affine(features))`` scaled to
  the actuator range. Alone, a rest point of the loop is wherever ``mu(s) = u``: nothing
  forces the error there to zero, so a plant whose steady input differs from the trained
  one settles off its set-point; inside the internal-model structure
  (``procrl.plant.structure``) every rest point is on the set-point.
- ``velocity``: a gain-scheduled PI in velocity form,
  ``u_t = clip(u_{t-1} + k_i(s_t) e_t + sum_j c_j(s_t) d_j, u_min, u_max)``, where the
  ``d_j`` are the first differences the state holds (``e_t - e_{t-1}``, whose ``c`` is
  the PI's ``k_p``, the other error and output differences, ``u_{t-1} - u_{t-2}``, …)
  and ``k_i > 0`` and the ``c_j`` come from the network. At a rest point every
  difference is zero, so with ``u`` inside its bounds ``u_t = u_{t-1}`` leaves
  ``k_i(s) e = 0`` and, ``k_i`` being positive, ``e = 0``: offset-free by construction,
  whatever the plant and the weights. The integrator is the applied ``u_{t-1}`` itself,
  so the clip is the anti-windup (the input leaves a bound as soon as the increment
  turns). While anything moves, any increment is reachable through the ``c_j``
  (:class:`procrl.rl.velocity_actor.VelocityOutput`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from procrl.rl.velocity_actor import VelocityOutput

CELLS = {"lstm": nn.LSTM, "gru": nn.GRU}
# A saved network section (run config, controller file) without ``actor`` holds this one.
ACTOR_UNNAMED = "absolute"
ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "silu": nn.SiLU}


@dataclass(frozen=True)
class NetworkSpec:
    """Architecture of the actor and critic, checked on creation (the ``network`` config group).

    Parameters
    ----------
    kind : {"recurrent", "mlp"}
        The paper's RNN over the window, or a feed-forward net on the flattened window.
    cell : {"lstm", "gru"}
        Recurrent cell (``kind: recurrent`` only).
    hidden_size : int > 0
        Units of the RNN (or of each MLP layer).
    num_layers : int > 0
        Stacked RNN layers (or MLP hidden layers).
    activation : {"relu", "tanh", "elu", "silu"}
        Non-linearity of the critic's feed-forward layers and of the MLP layers.
    actor : {"absolute", "velocity"}
        What the actor's last layer produces: the input itself (the paper's; offset-free
        inside ``structure=internal_model``) or the gains of a velocity-form PI step
        (offset-free on its own; needs ``state.d_a >= 1``).
    critic_sees_plant : bool
        An asymmetric actor-critic: the critic's value head also reads each training
        copy's drawn plant and unmeasured loads (``plant_parameters``), which the actor,
        like any deployed controller, never sees. The critic is used in training only.
    """

    kind: str = "recurrent"
    cell: str = "lstm"
    hidden_size: int = 150
    num_layers: int = 1
    activation: str = "relu"
    actor: str = "absolute"
    critic_sees_plant: bool = False

    def __post_init__(self) -> None:
        if self.kind not in NETWORKS:
            raise ValueError(f"network.kind must be one of {sorted(NETWORKS)}, got {self.kind!r}")
        if self.cell not in CELLS:
            raise ValueError(f"network.cell must be one of {sorted(CELLS)}, got {self.cell!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(
                f"network.activation must be one of {sorted(ACTIVATIONS)}, got {self.activation!r}"
            )
        if self.actor not in ACTOR_OUTPUTS:
            raise ValueError(
                f"network.actor must be one of {sorted(ACTOR_OUTPUTS)}, got {self.actor!r}"
            )
        if not isinstance(self.critic_sees_plant, bool):
            raise ValueError(
                f"network.critic_sees_plant must be true or false, got {self.critic_sees_plant!r}"
            )
        for name in ("hidden_size", "num_layers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"network.{name} must be an integer > 0, got {value!r}")

    def as_dict(self) -> dict[str, object]:
        return asdict(self)

    @property
    def window_padding(self) -> str:
        """What the window holds before the episode start (``procrl.plant.transforms``):
        ``"rest"``, the loop at rest at zero (``y = 0``, ``e = 0``, as the PI's
        ``e_{-1} = 0``), for the velocity actor, whose first proportional move is
        ``k_p (e_0 - e_{-1})``; ``"same"``, the first sample repeated, for the paper's."""
        return "same" if self.actor == "absolute" else "rest"

    def make_actor(self, dims: Dims) -> nn.Module:
        return NETWORKS[self.kind][0](dims, self)

    def make_critic(self, dims: Dims) -> nn.Module:
        return NETWORKS[self.kind][1](dims, self)


@dataclass(frozen=True)
class Dims:
    """Sizes and bounds a network needs, read from the env's specs."""

    window: int  # d_y + 1 samples
    n_features: int  # 2 n_y (+ n_aux): (y, sp - y) per output, then y_aux
    d_a: int
    n_u: int
    u_min: float | tuple[float, ...]  # one number, or one per input
    u_max: float | tuple[float, ...]
    # The window is read as (feature - y_offset) / y_scale: one number for every feature
    # (the SISO paper plant: typical |y|), or one per feature.
    y_scale: float | tuple[float, ...] = 1.0
    y_offset: float | tuple[float, ...] = 0.0
    u_start: float | tuple[float, ...] = 0.0  # the inputs before the start (an ODE's u0)
    n_plant: int = 0  # the critic's privileged features (plant_parameters); 0: none
    # The networks read and write the input as u · u_gain (one loop): a fine-tune
    # (init=) on a plant whose static gain is c times the one its networks were trained
    # on starts with u_gain = c, so the deployed actor, seeing the inputs it knows, makes
    # the outputs it made: the loop on the new plant is the trained loop (gain only).
    u_gain: float = 1.0

    def __post_init__(self) -> None:
        for name, size in (
            ("u_min", self.n_u),
            ("u_max", self.n_u),
            ("y_scale", self.n_features),
            ("y_offset", self.n_features),
            ("u_start", self.n_u),
        ):
            value = getattr(self, name)
            if isinstance(value, list | tuple):
                if len(value) != size:
                    raise ValueError(f"dims.{name} holds {len(value)} values, not {size}")
                object.__setattr__(self, name, tuple(float(v) for v in value))

    def as_dict(self) -> dict[str, object]:
        """The fields a controller file records (``y_offset`` and ``u_start`` only when
        set, so a SISO controller's file reads as before)."""
        fields = asdict(self)
        del fields["n_plant"]  # the critic's, in training only: no controller reads it
        for name in ("y_offset", "u_start"):
            if fields[name] == 0.0:
                del fields[name]
        if fields["u_gain"] == 1.0:
            del fields["u_gain"]
        return fields

    @property
    def u_low(self) -> float | torch.Tensor:
        """``u_min`` as the actor's clamp takes it (a tensor ``[n_u]`` for several)."""
        return _constant(self.u_min)

    @property
    def u_high(self) -> float | torch.Tensor:
        return _constant(self.u_max)


def _constant(value: float | tuple[float, ...]) -> float | torch.Tensor:
    """A number stays a number (the SISO arithmetic exactly as before); a tuple becomes a
    float32 tensor."""
    return torch.tensor(value, dtype=torch.float32) if isinstance(value, tuple) else value


class _Scaling(nn.Module):
    """Maps between physical inputs and ``[-1, 1]``, and scales the window."""

    def __init__(self, dims: Dims) -> None:
        super().__init__()
        # Plain floats, not buffers: the losses swap every tensor of a module in and out
        # at each call, and these are fixed by ``dims`` (saved with a controller).
        # One tensor per constant when inputs or features differ (plain attributes too).
        low, high = dims.u_low, dims.u_high
        self.u_mid = (high + low) / 2
        self.u_half = (high - low) / 2
        self.u_gain = float(dims.u_gain)  # Dims.u_gain: 1 but in a fine-tune's networks
        self.y_scale = _constant(dims.y_scale)
        self.y_offset = _constant(dims.y_offset)

    def u_to_unit(self, u: torch.Tensor) -> torch.Tensor:
        if self.u_gain != 1.0:
            u = u * self.u_gain
        return (u - self.u_mid) / self.u_half

    def unit_to_u(self, unit: torch.Tensor) -> torch.Tensor:
        u = self.u_mid + self.u_half * unit
        return u if self.u_gain == 1.0 else u / self.u_gain

    def window(self, window: torch.Tensor) -> torch.Tensor:
        if isinstance(self.y_offset, torch.Tensor):
            window = window - self.y_offset
        return window / self.y_scale


class _AbsoluteOutput(nn.Module):
    """The paper's output: ``u_t = tanh(raw)`` mapped onto ``[u_min, u_max]``."""

    def __init__(self, dims: Dims) -> None:
        super().__init__()
        self.scaling = _Scaling(dims)
        self.raw_size = dims.n_u

    def forward(
        self, raw: torch.Tensor, window: torch.Tensor, u_history: torch.Tensor | None
    ) -> torch.Tensor:
        return self.scaling.unit_to_u(torch.tanh(raw))

    def init_layer(self, layer: nn.Linear, gains: tuple[float, float] | None = None) -> None:
        """Leave torch's initialisation of the last layer as it is."""
        if gains is not None:
            raise ValueError("initial PI gains need network.actor=velocity")


ACTOR_OUTPUTS: dict[str, type[nn.Module]] = {
    "absolute": _AbsoluteOutput,
    "velocity": VelocityOutput,
}


def _flat_inputs(scaling: _Scaling, u_history: torch.Tensor | None) -> list[torch.Tensor]:
    if u_history is None:
        return []
    return [scaling.u_to_unit(u_history).flatten(-2)]


class _RecurrentEncoder(nn.Module):
    """Runs the RNN over the scaled window; returns its final hidden state ``[*, hidden]``."""

    def __init__(self, dims: Dims, spec: NetworkSpec) -> None:
        super().__init__()
        self.scaling = _Scaling(dims)
        self.rnn = CELLS[spec.cell](
            dims.n_features, spec.hidden_size, spec.num_layers, batch_first=True
        )

    def forward(self, window: torch.Tensor) -> torch.Tensor:
        batch = window.shape[:-2]
        window = self.scaling.window(window)
        output, _ = self.rnn(window.reshape(-1, *window.shape[-2:]))
        return output[:, -1].reshape(*batch, -1)


class _FlatWindow(nn.Module):
    """The MLP's view of the window: scaled and flattened ``[*, window * features]`` (the
    MLP critic's state stage)."""

    def __init__(self, dims: Dims) -> None:
        super().__init__()
        self.scaling = _Scaling(dims)

    def forward(self, window: torch.Tensor) -> torch.Tensor:
        return self.scaling.window(window).flatten(-2)


class RecurrentActor(nn.Module):
    """The paper's actor: RNN over the window, final hidden state → affine → output stage
    (``network.actor``: the input itself, or the gains of a velocity-form PI step)."""

    def __init__(self, dims: Dims, spec: NetworkSpec) -> None:
        super().__init__()
        self.scaling = _Scaling(dims)
        self.output = ACTOR_OUTPUTS[spec.actor](dims)
        self.encoder = _RecurrentEncoder(dims, spec)
        self.head = nn.Linear(spec.hidden_size + dims.d_a * dims.n_u, self.output.raw_size)
        self.output.init_layer(self.head)

    def start_from_pi(self, k_p: float, k_i: float) -> None:
        """Start the velocity actor at the PI gains ``k_p``, ``k_i`` (``warm_start=pi``)."""
        self.output.init_layer(self.head, (k_p, k_i))

    def forward(self, window: torch.Tensor, u_history: torch.Tensor | None = None) -> torch.Tensor:
        hidden = self.encoder(window)
        features = torch.cat([hidden, *_flat_inputs(self.scaling, u_history)], dim=-1)
        return self.output(self.head(features), window, u_history)


class _ValueHead(nn.Module):
    """The critic's last stage: ``[state encoding, scaled u_t, scaled past inputs]`` (and
    the copy's ``plant_parameters`` for an asymmetric critic) → ``Q``."""

    def __init__(self, dims: Dims, net: nn.Sequential) -> None:
        super().__init__()
        self.scaling = _Scaling(dims)
        self.net = net
        self.has_history = dims.d_a > 0

    def forward(
        self, action: torch.Tensor, encoding: torch.Tensor, *rest: torch.Tensor
    ) -> torch.Tensor:
        # rest: u_history when d_a > 0, then plant_parameters when the critic sees them
        u_history = rest[0] if self.has_history and rest else None
        plant = [p for p in (rest[1:] if self.has_history else rest) if p is not None]
        u = [self.scaling.u_to_unit(action), *_flat_inputs(self.scaling, u_history)]
        return self.net(torch.cat([encoding, *u, *plant], dim=-1))


def _critic_inputs(dims: Dims, spec: NetworkSpec) -> int:
    """The value head's inputs beside the state encoding: ``u_t``, the past inputs and,
    for an asymmetric critic, the privileged features."""
    if spec.critic_sees_plant and not dims.n_plant:
        raise ValueError(
            "network.critic_sees_plant needs the env to observe plant_parameters "
            "(make_env(..., privileged=True))"
        )
    return (dims.d_a + 1) * dims.n_u + (dims.n_plant if spec.critic_sees_plant else 0)


class RecurrentCritic(nn.Module):
    """The paper's critic: RNN final hidden state with the scaled action → one layer → ``Q``.

    Two stages, ``state_encoder`` (the RNN over the window: a function of the state
    alone) and ``value_head``: the training step encodes a batch once for both the
    critic's and the actor's loss (``procrl.rl.agents.make_critic``).
    """

    def __init__(self, dims: Dims, spec: NetworkSpec) -> None:
        super().__init__()
        self.state_encoder = _RecurrentEncoder(dims, spec)
        inputs = spec.hidden_size + _critic_inputs(dims, spec)
        self.value_head = _ValueHead(dims, _mlp(inputs, 1, spec, hidden_layers=1))

    def forward(
        self, action: torch.Tensor, window: torch.Tensor, u_history: torch.Tensor | None = None
    ) -> torch.Tensor:
        return self.value_head(action, self.state_encoder(window), u_history)


def _mlp(inputs: int, outputs: int, spec: NetworkSpec, hidden_layers: int) -> nn.Sequential:
    # torchrl.modules.MLP builds this same Sequential (the same keys and, seeded, the same
    # weights to the last bit), but importing it would load torchrl and tensordict with
    # every Controller, which needs torch alone (about 5 s more of its import here).
    layers: list[nn.Module] = []
    for _ in range(hidden_layers):
        layers += [nn.Linear(inputs, spec.hidden_size), ACTIVATIONS[spec.activation]()]
        inputs = spec.hidden_size
    return nn.Sequential(*layers, nn.Linear(inputs, outputs))


class MLPActor(nn.Module):
    """Feed-forward actor on the flattened window and past inputs (what the paper replaces)."""

    def __init__(self, dims: Dims, spec: NetworkSpec) -> None:
        super().__init__()
        self.scaling = _Scaling(dims)
        self.window = _FlatWindow(dims)  # no weights: the saved keys are net.*
        self.output = ACTOR_OUTPUTS[spec.actor](dims)
        self.net = _mlp(
            dims.window * dims.n_features + dims.d_a * dims.n_u,
            self.output.raw_size,
            spec,
            spec.num_layers,
        )
        self.output.init_layer(self.net[-1])

    def start_from_pi(self, k_p: float, k_i: float) -> None:
        """Start the velocity actor at the PI gains ``k_p``, ``k_i`` (``warm_start=pi``)."""
        self.output.init_layer(self.net[-1], (k_p, k_i))

    def forward(self, window: torch.Tensor, u_history: torch.Tensor | None = None) -> torch.Tensor:
        features = [self.window(window), *_flat_inputs(self.scaling, u_history)]
        return self.output(self.net(torch.cat(features, dim=-1)), window, u_history)


class MLPCritic(nn.Module):
    """Feed-forward critic on the flattened window, past inputs and the scaled action
    (the same two stages as :class:`RecurrentCritic`; the state stage has no weights)."""

    def __init__(self, dims: Dims, spec: NetworkSpec) -> None:
        super().__init__()
        self.state_encoder = _FlatWindow(dims)
        state_size = dims.window * dims.n_features
        net = _mlp(state_size + _critic_inputs(dims, spec), 1, spec, spec.num_layers)
        self.value_head = _ValueHead(dims, net)

    def forward(
        self, action: torch.Tensor, window: torch.Tensor, u_history: torch.Tensor | None = None
    ) -> torch.Tensor:
        return self.value_head(action, self.state_encoder(window), u_history)


NETWORKS: dict[str, tuple[type[nn.Module], type[nn.Module]]] = {
    "recurrent": (RecurrentActor, RecurrentCritic),
    "mlp": (MLPActor, MLPCritic),
}
