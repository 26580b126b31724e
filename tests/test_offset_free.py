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
    """The window and input history the actor sees with the loop at rest at input ``u``
    (``setpoint``, ``d_out``, ``d_in``: numbers, or arrays of ``u``'s length)."""
    u = torch.as_tensor(u, dtype=torch.float64).reshape(-1, 1, 1)
    setpoint, d_out, d_in = (
        torch.as_tensor(np.asarray(v, dtype=float)).reshape(-1, 1, 1)
        for v in (setpoint, d_out, d_in)
    )
    y = plant.steady_state_gain * (u + d_in) + d_out
    sample = torch.cat([y, setpoint - y], dim=-1)
    return sample.expand(-1, DIMS.window, 2), u.expand(-1, DIMS.d_a, 1), y.reshape(-1)


def rest_errors(net, plant: PlantSpec, cases) -> list[list[float]]:
    """Per case ``(setpoint, d_out, d_in)``, ``sp - y`` at every rest point with the input
    strictly inside its bounds: sign changes of ``mu(s(u)) - u`` on a grid, then bisection
    of all of them at once (one actor call per halving)."""
    setpoint, d_out, d_in = (np.asarray(column, dtype=float) for column in zip(*cases, strict=True))

    def excess(u, case):
        window, history, _ = rest_state(u, plant, setpoint[case], d_out[case], d_in[case])
        with torch.no_grad():
            return (net(window, history).reshape(-1) - history[:, -1, 0]).numpy()

    grid = np.linspace(DIMS.u_min, DIMS.u_max, 4001)[1:-1]
    every = np.repeat(np.arange(len(cases)), grid.size)
    values = excess(np.tile(grid, len(cases)), every).reshape(len(cases), grid.size)
    case, i = np.nonzero(np.sign(values[:, :-1]) != np.sign(values[:, 1:]))
    low, high = grid[i], grid[i + 1]
    sign_low = np.sign(excess(low, case))
    for _ in range(60):  # bisection to float64 resolution
        middle = (low + high) / 2
        same = np.sign(excess(middle, case)) == sign_low
        low, high = np.where(same, middle, low), np.where(same, high, middle)
    _, _, y = rest_state(low, plant, setpoint[case], d_out[case], d_in[case])
    errors: list[list[float]] = [[] for _ in cases]
    for k, e in zip(case, setpoint[case] - y.numpy(), strict=True):
        errors[k].append(float(e))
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
            for (setpoint, _, _), errors in zip(CASES, rest_errors(net, plant, CASES), strict=True):
                assert errors, "a reachable set-point has a rest point"
                assert max(abs(e) for e in errors) < 1e-6, (seed, scale, setpoint, errors)


@pytest.mark.parametrize("spec", SPECS.values(), ids=SPECS.keys())
def test_the_absolute_actor_has_rest_points_off_the_setpoint(spec):
    absolute = NetworkSpec(**{**spec.as_dict(), "actor": "absolute"})
    worst = max(
        abs(e)
        for seed in range(3)
        for errors in rest_errors(actor(absolute, seed), PAPER, CASES)
        for e in errors
    )
    assert worst > 0.1


def settle(net, plants: list[PlantSpec], cases, steps: int):
    """Closed loops from rest in float64, one per plant and case ``(setpoint, d_out,
    d_in)``, batched through ``net``; returns the errors and inputs of every sample,
    ``[plants, cases, steps]``."""
    systems = [plant.state_space() for plant in plants]
    assert not any(d.any() for _, _, _, d in systems)
    setpoint, d_out, d_in = (np.asarray(column, dtype=float) for column in zip(*cases, strict=True))
    xs = [np.zeros((len(cases), a.shape[0])) for a, _, _, _ in systems]
    loops = len(plants) * len(cases)
    window = torch.zeros(loops, DIMS.window, 2, dtype=torch.float64)  # "rest" padding
    history = torch.zeros(loops, DIMS.d_a, 1, dtype=torch.float64)
    errors, inputs = [], []
    for _ in range(steps):
        y = np.concatenate([x @ c[0] for x, (_, _, c, _) in zip(xs, systems, strict=True)])
        y = y + np.tile(d_out, len(plants))
        e = np.tile(setpoint, len(plants)) - y
        sample = torch.tensor(np.stack([y, e], axis=-1)).unsqueeze(1)
        window = torch.cat([window[:, 1:], sample], dim=1)
        with torch.no_grad():
            u = net(window, history)
        history = torch.cat([history[:, 1:], u.unsqueeze(1)], dim=1)
        u = u[:, 0].numpy().reshape(len(plants), len(cases))
        for k, (a, b, _, _) in enumerate(systems):
            xs[k] = xs[k] @ a.T + np.outer(u[k] + d_in, b[:, 0])
        errors.append(e.reshape(len(plants), len(cases)))
        inputs.append(u)
    return np.stack(errors, axis=-1), np.stack(inputs, axis=-1)


@pytest.mark.slow
def test_fresh_velocity_actors_settle_on_the_setpoint_of_drifted_plants():
    """Each fresh actor steps every plant's loops in one batch."""
    names = ["nominal", "gain x1.25", "gain x0.75", "delay +1", "slower x1.3"]
    for seed in range(2):
        net = actor(SPECS["lstm"], seed)
        errors, inputs = settle(net, [PLANTS[n] for n in names], CASES[:3], steps=1500)
        for k, name in enumerate(names):
            for j, case in enumerate(CASES[:3]):
                settled = np.abs(np.diff(inputs[k, j, -100:])).max() < 1e-9
                assert settled, f"the loop settled: {name}, {case}, seed {seed}"
                assert abs(errors[k, j, -1]) < 1e-6, (name, case, seed)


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
