"""The velocity actor is offset-free by construction: every rest point of the closed loop
with the input inside its bounds has zero tracking error, for any weights and plant.

Two checks, both in float64 (in float32 a rest point can hold an error of up to half an
ulp of ``u`` over ``k_i``, about 1e-5 here):

- the rest map: with constant set-point and disturbance, the plant at rest holds
  ``y = G(1) (u + d_in) + d_out``, so the state the actor sees at rest is a function of
  the steady input ``u`` alone; rest points are the zeros of ``mu(s(u)) - u``. They are
  found by bisection over the whole actuator range, and the error at each is checked.
  The paper's absolute actor fails the same check, so the check can fail;
- closed-loop simulations, from rest, of freshly initialised actors on drifted plants
  with step disturbances, until the loop settles.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from procrl.plant.lti import PlantSpec
from procrl.rl.networks import Dims, NetworkSpec

PAPER = PlantSpec(num=[0.05], den=[1, -0.86, 0, 0], dt=1.0, u_min=-10.0, u_max=30.0)
SECOND_ORDER = PlantSpec(num=[0.1], den=[1, -1.2, 0.35, 0, 0], dt=1.0, u_min=-10.0, u_max=30.0)
PLANTS = {
    "nominal": PAPER,
    "gain x0.75": PAPER.perturbed(gain=0.75),
    "gain x1.25": PAPER.perturbed(gain=1.25),
    "slower x1.3": PAPER.perturbed(time_constant=1.3),
    "faster x0.7": PAPER.perturbed(time_constant=0.7),
    "delay +1": PAPER.perturbed(delay=1),
    "delay -1": PAPER.perturbed(delay=-1),
    "second order": SECOND_ORDER,
}
SPECS = {
    "lstm": NetworkSpec(hidden_size=16, actor="velocity"),
    "gru2": NetworkSpec(
        cell="gru", hidden_size=16, num_layers=2, activation="tanh", actor="velocity"
    ),
    "mlp": NetworkSpec(kind="mlp", hidden_size=16, num_layers=2, actor="velocity"),
}
DIMS = Dims(window=3, n_features=2, d_a=2, n_u=1, u_min=-10.0, u_max=30.0, y_scale=5.0)
# (set-point, output disturbance, input disturbance): every set-point reachable
CASES = [(3.0, 0.0, 0.0), (1.0, 0.5, 0.0), (4.5, 0.0, 1.4), (0.5, -0.5, -1.4)]


def actor(spec: NetworkSpec, seed: int, *, scale: float = 1.0) -> torch.nn.Module:
    """A freshly initialised actor in float64; ``scale`` multiplies every weight matrix
    (large ``scale``: an arbitrary, far-from-initial policy)."""
    torch.manual_seed(seed)
    net = spec.make_actor(DIMS).double().eval()
    with torch.no_grad():
        for parameter in net.parameters():
            if parameter.dim() > 1:
                parameter.mul_(scale)
    return net


def rest_state(u: np.ndarray, plant: PlantSpec, setpoint, d_out, d_in):
    """The window and input history the actor sees with the loop at rest at input ``u``."""
    u = torch.as_tensor(u, dtype=torch.float64).reshape(-1, 1, 1)
    y = plant.steady_state_gain * (u + d_in) + d_out
    sample = torch.cat([y, setpoint - y], dim=-1)
    return sample.expand(-1, DIMS.window, 2), u.expand(-1, DIMS.d_a, 1), y.reshape(-1)


def rest_errors(net, plant: PlantSpec, setpoint, d_out, d_in) -> list[float]:
    """``sp - y`` at every rest point with the input strictly inside its bounds."""

    def excess(u):
        window, history, _ = rest_state(u, plant, setpoint, d_out, d_in)
        with torch.no_grad():
            return (net(window, history).reshape(-1) - history[:, -1, 0]).numpy()

    grid = np.linspace(DIMS.u_min, DIMS.u_max, 4001)[1:-1]
    values = excess(grid)
    errors = []
    for i in np.flatnonzero(np.sign(values[:-1]) != np.sign(values[1:])):
        low, high = grid[i], grid[i + 1]
        for _ in range(60):  # bisection to float64 resolution
            middle = (low + high) / 2
            if np.sign(excess(np.array([middle]))[0]) == np.sign(excess(np.array([low]))[0]):
                low = middle
            else:
                high = middle
        _, _, y = rest_state(np.array([low]), plant, setpoint, d_out, d_in)
        errors.append(float(setpoint - y[0]))
    return errors


# every plant with the LSTM; the other networks on the nominal, a drifted and another plant
COMBINATIONS = [("lstm", name) for name in PLANTS] + [
    (spec, plant) for spec in ("gru2", "mlp") for plant in ("nominal", "gain x1.25", "second order")
]


@pytest.mark.parametrize(("spec", "plant"), COMBINATIONS, ids=[f"{s}-{p}" for s, p in COMBINATIONS])
def test_every_rest_point_of_the_velocity_actor_has_zero_error(spec, plant):
    spec, plant = SPECS[spec], PLANTS[plant]
    for seed in range(3):
        for scale in (1.0, 30.0):
            net = actor(spec, seed, scale=scale)
            for setpoint, d_out, d_in in CASES:
                errors = rest_errors(net, plant, setpoint, d_out, d_in)
                assert errors, "a reachable set-point has a rest point"
                assert max(abs(e) for e in errors) < 1e-6, (seed, scale, setpoint, errors)


@pytest.mark.parametrize("spec", SPECS.values(), ids=SPECS.keys())
def test_the_absolute_actor_has_rest_points_off_the_setpoint(spec):
    absolute = NetworkSpec(**{**spec.as_dict(), "actor": "absolute"})
    worst = max(
        abs(e)
        for seed in range(3)
        for setpoint, d_out, d_in in CASES
        for e in rest_errors(actor(absolute, seed), PAPER, setpoint, d_out, d_in)
    )
    assert worst > 0.1


def settle(net, plant: PlantSpec, setpoint: float, d_out: float, d_in: float, steps: int):
    """Closed loop from rest in float64; returns the errors and inputs of every sample."""
    a, b, c, d = plant.state_space()
    x = np.zeros((a.shape[0], 1))
    window, history = [], [0.0] * DIMS.d_a
    errors, inputs = [], []
    for _ in range(steps):
        y = float((c @ x)[0, 0]) + d_out
        sample = [y, setpoint - y]
        window = [*(window or [[0.0, 0.0]] * DIMS.window)[1:], sample]  # "rest" padding
        with torch.no_grad():
            u = float(
                net(
                    torch.tensor([window], dtype=torch.float64),
                    torch.tensor(history, dtype=torch.float64).reshape(1, -1, 1),
                )
            )
        history = [*history[1:], u]
        errors.append(setpoint - y)
        inputs.append(u)
        x = a @ x + b * (u + d_in)
        assert not d.any()
    return np.array(errors), np.array(inputs)


@pytest.mark.parametrize("name", ["nominal", "gain x1.25", "gain x0.75", "delay +1", "slower x1.3"])
def test_fresh_velocity_actors_settle_on_the_setpoint_of_drifted_plants(name):
    for seed in range(2):
        net = actor(SPECS["lstm"], seed)
        for setpoint, d_out, d_in in CASES[:3]:
            errors, inputs = settle(net, PLANTS[name], setpoint, d_out, d_in, steps=1500)
            assert np.abs(np.diff(inputs[-100:])).max() < 1e-9, "the loop settled"
            assert abs(errors[-1]) < 1e-6


def test_the_velocity_actor_leaves_a_bound_as_soon_as_the_error_turns():
    """Anti-windup: the integrator is the applied input, so the input saturated at
    ``u_max`` comes off it on the first sample of negative error."""
    net = actor(SPECS["lstm"], 0)
    window = torch.tensor([[[3.2, -0.2]] * 3], dtype=torch.float64)
    history = torch.full((1, 2, 1), DIMS.u_max, dtype=torch.float64)
    with torch.no_grad():
        assert float(net(window, history)) < DIMS.u_max
        held = net(torch.tensor([[[2.8, 0.2]] * 3], dtype=torch.float64), history)
    assert float(held) == DIMS.u_max  # positive error at the upper bound: stays there


@pytest.mark.parametrize(
    ("dims", "message"),
    [
        (Dims(window=3, n_features=2, d_a=0, n_u=1, u_min=0.0, u_max=1.0), "state.d_a >= 1"),
        (
            Dims(window=3, n_features=4, d_a=2, n_u=1, u_min=0.0, u_max=1.0),
            "network.actor=absolute",
        ),
    ],
)
def test_the_velocity_actor_refuses_a_state_it_cannot_work_from(dims, message):
    with pytest.raises(ValueError, match=message):
        NetworkSpec(actor="velocity").make_actor(dims)
