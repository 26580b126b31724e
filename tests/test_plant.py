"""The LTI plant: dynamics against python-control, specs, seeding, resets, bad input."""

from __future__ import annotations

import control
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

from conftest import PAPER, rollout_with_inputs
from procrl.plant.disturbances import Disturbances
from procrl.plant.family import PlantRandomization, companion
from procrl.plant.lti import LTIPlant, PlantSpec
from procrl.plant.setpoints import PiecewiseConstantSetpoints

SETPOINTS = PiecewiseConstantSetpoints(0, 5, integer=True)
SECOND_ORDER = dict(num=[0.1], den=[1, -1.2, 0.35], dt=1.0, u_min=-50.0, u_max=50.0)
# K e^{-3 s} / (10 s + 1), sampled at 1 s by zero-order hold, dead time as 3 samples.
FOPDT = dict(num=[2.0], den=[10.0, 1.0], dt=None, sample_time=1.0, delay=3, u_min=-50, u_max=50)


def reference_system(fields: dict) -> control.TransferFunction:
    """The discrete system built independently of PlantSpec, with python-control."""
    if fields.get("dt") is None:
        system = control.c2d(control.tf(fields["num"], fields["den"]), fields["sample_time"])
    else:
        system = control.tf(fields["num"], fields["den"], fields["dt"])
    delay = fields.get("delay", 0)
    return system * control.tf([1], [1] + [0] * delay, system.dt) if delay else system


@pytest.mark.parametrize("fields", [PAPER, SECOND_ORDER, FOPDT], ids=["paper", "2nd", "fopdt"])
@pytest.mark.parametrize("batch", [(), (5,)], ids=["unbatched", "batched"])
def test_step_response_matches_python_control(fields, batch):
    steps = 60
    generator = torch.Generator().manual_seed(1)
    u = -5 + 20 * torch.rand(*batch, steps, 1, generator=generator)
    plant = LTIPlant(PlantSpec(**fields), SETPOINTS, horizon=steps, batch_size=batch, seed=0)
    y = torch.stack([td["next", "y_true"] for td in rollout_with_inputs(plant, u)], dim=-2)
    system = reference_system(fields)
    for index in np.ndindex(*batch):
        inputs = u[index].squeeze(-1).double().numpy()
        response = control.forced_response(system, T=np.arange(steps + 1), U=np.r_[inputs, 0.0])
        # y_{t+1} under "next" of step t; y_0 = 0 at rest.
        np.testing.assert_allclose(y[index].squeeze(-1), response.y[0, 1:], rtol=1e-5, atol=1e-5)


def test_fopdt_matches_the_zero_order_hold_formula():
    a, b = np.exp(-1 / 10), 2.0 * (1 - np.exp(-1 / 10))
    u = torch.linspace(0, 10, 40).reshape(40, 1)
    plant = LTIPlant(PlantSpec(**FOPDT), SETPOINTS, horizon=40, seed=0)
    y = [td["next", "y_true"].item() for td in rollout_with_inputs(plant, u)]
    expected, previous = [], 0.0
    for t in range(40):  # y_{t+1} = a y_t + b u_{t-3}
        previous = a * previous + (b * u[t - 3].item() if t >= 3 else 0.0)
        expected.append(previous)
    np.testing.assert_allclose(y, expected, rtol=1e-5, atol=1e-5)


def test_paper_plant_outputs_zero_for_three_steps_whatever_the_input(paper_plant):
    plant = LTIPlant(paper_plant, SETPOINTS, batch_size=(2,), seed=0)
    u = torch.full((2, 3, 1), 25.0)
    y = [td["next", "y_true"] for td in rollout_with_inputs(plant, u)]
    assert torch.all(y[0] == 0) and torch.all(y[1] == 0)
    assert torch.allclose(y[2], torch.full((2, 1), 0.05 * 25.0))


def test_input_is_clipped_to_the_actuator_limits(paper_plant):
    plant = LTIPlant(paper_plant, SETPOINTS, seed=0)
    steps = rollout_with_inputs(plant, torch.tensor([[100.0], [-100.0], [0.0], [0.0]]))
    assert steps[0]["next", "u_last"].item() == 30.0
    assert steps[1]["next", "u_last"].item() == -10.0
    assert steps[2]["next", "y_true"].item() == pytest.approx(0.05 * 30.0)
    assert steps[3]["next", "y_true"].item() == pytest.approx(0.86 * 1.5 + 0.05 * -10.0)


@pytest.mark.parametrize("batch", [(1,), (64,)])
def test_check_env_specs_passes_for_the_plant(paper_plant, batch):
    check_env_specs(LTIPlant(paper_plant, SETPOINTS, batch_size=batch, seed=0))


def test_partial_reset_resets_only_the_chosen_plants(paper_plant):
    plant = LTIPlant(paper_plant, SETPOINTS, batch_size=(4,), seed=0)
    td = plant.reset()
    for _ in range(6):
        td = step_mdp(plant.step(td.set("action", torch.full((4, 1), 10.0))))
    before = td.clone()
    chosen = torch.tensor([[True], [False], [True], [False]])
    after = plant.reset(td.set("_reset", chosen))
    assert after["t"].squeeze(-1).tolist() == [0, 6, 0, 6]
    assert torch.all(after["x"][[0, 2]] == 0)
    assert torch.equal(after["x"][[1, 3]], before["x"][[1, 3]])
    assert torch.equal(after["setpoint"][[1, 3]], before["setpoint"][[1, 3]])
    # the kept copies keep stepping on from where they were
    nxt = plant.step(after.set("action", torch.full((4, 1), 10.0)))
    assert nxt["next", "t"].squeeze(-1).tolist() == [1, 7, 1, 7]


def test_noise_reaches_the_measured_output_only(paper_plant):
    plant = LTIPlant(
        paper_plant, SETPOINTS, batch_size=(256,), disturbances=Disturbances(noise_std=0.2), seed=0
    )
    td = plant.reset()
    assert torch.all(td["y_true"] == 0)
    assert td["y"].std().item() == pytest.approx(0.2, rel=0.15)


def test_step_output_disturbance_starts_at_its_time(paper_plant):
    plant = LTIPlant(
        paper_plant,
        SETPOINTS,
        disturbances=Disturbances(output_step=0.5, output_step_time=3),
        seed=0,
    )
    y = [td["next", "y_true"].item() for td in rollout_with_inputs(plant, torch.zeros(5, 1))]
    assert y == pytest.approx([0.0, 0.0, 0.5, 0.5, 0.5])


def test_step_input_disturbance_loads_the_process_input_not_the_observed_one(paper_plant):
    plant = LTIPlant(
        paper_plant,
        SETPOINTS,
        disturbances=Disturbances(input_step=2.0, input_step_time=1),
        seed=0,
    )
    steps = rollout_with_inputs(plant, torch.zeros(6, 1))
    y = [td["next", "y_true"].item() for td in steps]
    # the load enters with the move of sample 1 and reaches y three samples later
    assert y == pytest.approx([0.0, 0.0, 0.0, 0.1, 0.186, 0.25996])
    assert all(td["next", "u_last"].item() == 0.0 for td in steps)  # the actuator's u


def test_a_perturbed_plant_scales_the_gain_moves_the_poles_and_shifts_the_dead_time(paper_plant):
    gain = paper_plant.perturbed(gain=1.25)
    assert gain.num == pytest.approx((0.0625,)) and gain.den == paper_plant.den
    slower = paper_plant.perturbed(time_constant=1.3)
    # tau = -1 / ln(p): the pole's time constant 1.3 times longer, the static gain kept
    assert -1 / np.log(-slower.den[1]) == pytest.approx(1.3 * -1 / np.log(0.86))
    assert slower.steady_state_gain == pytest.approx(paper_plant.steady_state_gain)
    longer, shorter = paper_plant.perturbed(delay=1), paper_plant.perturbed(delay=-1)
    assert longer.den == (1.0, -0.86, 0.0, 0.0, 0.0) and shorter.den == (1.0, -0.86, 0.0)
    for plant in (longer, shorter):
        assert plant.steady_state_gain == pytest.approx(paper_plant.steady_state_gain)
    u = torch.ones(8, 1)
    first = [td["next", "y_true"].item() for td in rollout_with_inputs(make(shorter), u)]
    assert first[:2] == pytest.approx([0.0, 0.05])  # y_2 answers u_0, a sample sooner


def make(spec: PlantSpec) -> LTIPlant:
    return LTIPlant(spec, SETPOINTS, seed=0)


def test_dead_time_the_plant_does_not_have_is_refused(paper_plant):
    with pytest.raises(ValueError, match="cannot remove 3 sample"):
        paper_plant.perturbed(delay=-3)
    with pytest.raises(ValueError, match="gain factor"):
        paper_plant.perturbed(gain=0)
    second_order = PlantSpec(num=[0.1], den=[1, -1.2, 0.35])
    with pytest.raises(ValueError, match="cannot remove 1 sample"):
        second_order.perturbed(delay=-1)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        (dict(num=[], den=[1, -0.5]), "plant.num"),
        (dict(num=[1.0], den=[]), "plant.den"),
        (dict(num="0.05", den=[1, -0.5]), "plant.num"),
        (dict(num=[1, 2, 3], den=[1, -0.5]), "improper"),
        (dict(num=[0, 0], den=[1, -0.5]), "plant.num"),
        (dict(num=[1.0], den=[0, 1, -0.5]), "leading zero"),
        (dict(num=[1.0], den=[1, -0.5], u_min=5, u_max=5), "plant.u_min"),
        (dict(num=[1.0], den=[1, -0.5], u_min=10, u_max=-10), "plant.u_min"),
        (dict(num=[1.0], den=[1, -0.5], delay=-1), "plant.delay"),
        (dict(num=[1.0], den=[1, -0.5], delay=1.5), "plant.delay"),
        (dict(num=[[1.0], [2.0]], den=[1, -0.5]), "SISO"),
        (dict(num=[1.0], den=[1, -0.5], dt=None, sample_time=None), "plant.dt"),
        (dict(num=[1.0], den=[1, -0.5], dt=-1.0), "plant.dt"),
        (dict(num=[1.0], den=[1, -0.5], dt=1.0, sample_time=1.0), "plant.dt=null"),
        (dict(num=[float("nan")], den=[1, -0.5]), "plant.num"),
    ],
)
def test_bad_plant_is_refused_with_a_message_naming_the_field(fields, message):
    with pytest.raises(ValueError, match=message):
        PlantSpec(**fields)


def test_continuous_plant_is_sampled_at_sample_time():
    spec = PlantSpec(num=[1.0], den=[5.0, 1.0], dt=None, sample_time=0.5)
    assert spec.period == 0.5
    assert spec.steady_state_gain == pytest.approx(1.0)
    assert spec.is_stable


def test_unstable_plant_needs_the_flag_and_then_stays_finite():
    with pytest.raises(ValueError, match=r"plant\.allow_unstable"):
        PlantSpec(num=[1.0], den=[1, -1.5])
    with pytest.warns(UserWarning, match="unstable"):
        spec = PlantSpec(num=[1.0], den=[1, -1.5], allow_unstable=True, u_min=-1, u_max=1)
    plant = LTIPlant(spec, SETPOINTS, horizon=400, seed=0)
    steps = rollout_with_inputs(plant, torch.ones(400, 1))
    y = torch.stack([td["next", "y_true"] for td in steps])
    assert torch.isfinite(y).all() and y.abs().max() <= 1e6


FAMILY = {"gain": [0.75, 1.25], "time_constant": [0.7, 1.3], "delay": [-1, 1]}


def test_each_copy_runs_a_plant_of_the_family_drawn_at_reset(paper_plant):
    family = PlantRandomization.from_config(FAMILY, paper_plant)
    plant = LTIPlant(paper_plant, SETPOINTS, batch_size=(64,), randomize=family, seed=0)
    check_env_specs(plant)
    u = torch.ones(64, 300, 1)
    settled = rollout_with_inputs(plant, u)[-1]["next", "y_true"].squeeze(-1)
    gains = settled / paper_plant.steady_state_gain  # a unit input settles at the gain
    assert gains.min() >= 0.75 - 1e-4 and gains.max() <= 1.25 + 1e-4
    assert gains.std() > 0.1  # uniform on [0.75, 1.25]: std 0.144
    first = [td["next", "y_true"] for td in rollout_with_inputs(plant, u[:, :4])]
    delays = [next(k for k, y in enumerate(first) if y[i] != 0) for i in range(64)]
    assert set(delays) == {1, 2, 3}  # dead time 3 - 1, 3, 3 + 1 (y_{t+1} answers u_{t-d+1})
    before = plant._a_t.clone()
    plant.reset()
    assert not torch.equal(before, plant._a_t)  # a new draw at every reset


def test_a_partial_reset_draws_new_plants_only_for_the_reset_copies(paper_plant):
    family = PlantRandomization.from_config({"gain": [0.5, 1.5]}, paper_plant)
    plant = LTIPlant(paper_plant, SETPOINTS, batch_size=(4,), randomize=family, seed=0)
    plant.reset()
    before = plant._c_t.clone()
    chosen = torch.tensor([[True], [False], [True], [False]])
    plant.reset(TensorDict({"_reset": chosen}, batch_size=[4]))
    changed = (plant._c_t != before).flatten(1).any(-1)
    assert changed.tolist() == [True, False, True, False]


def test_no_ranges_is_the_nominal_plant_and_draws_nothing_more(paper_plant):
    assert PlantRandomization.from_config({"gain": None, "delay": None}, paper_plant) is None

    def after_reset(**options) -> torch.Tensor:
        disturbances = Disturbances(**options)
        plant = LTIPlant(paper_plant, SETPOINTS, batch_size=(4,), seed=0, disturbances=disturbances)
        plant.reset()
        return plant.rng.get_state()

    reference = torch.Generator().manual_seed(0)
    SETPOINTS.sample(torch.Size([4]), 201, 1, reference)  # the set-points: all a reset draws
    assert torch.equal(after_reset(), reference.get_state())  # the nominal run is unchanged
    assert not torch.equal(after_reset(random_output_step=0.5), reference.get_state())


@pytest.mark.parametrize(
    ("ranges", "message"),
    [
        ({"delay": [-3, 0]}, "cannot remove 3 sample"),
        ({"gain": [1.2, 0.8]}, "low <= high"),
        ({"gain": [0.0, 1.0]}, "numbers > 0"),
        ({"delay": [0.5, 1]}, "integers"),
        ({"pole": [0.9, 1.1]}, "plant.randomize.pole is not a range"),
    ],
)
def test_ranges_that_cannot_be_simulated_are_refused_up_front(paper_plant, ranges, message):
    with pytest.raises(ValueError, match=message):
        PlantRandomization.from_config(ranges, paper_plant)


@pytest.mark.parametrize("order", [3, 5])
def test_the_companion_realisation_has_the_plants_response(paper_plant, order):
    a, b, c, d = companion(paper_plant, order)
    response = control.step_response(control.ss(a, b, c, d, 1.0), 30)[1]
    reference = control.step_response(paper_plant.system, 30)[1]
    np.testing.assert_allclose(np.ravel(response), np.ravel(reference), atol=1e-12)


def canonical_form(plant: PlantSpec, order: int) -> tuple[np.ndarray, ...]:
    """The controllable canonical form with ``order`` states, built by hand from the
    coefficients of ``N z^k / D z^k`` (``k`` poles added at 0)."""
    num, den = (np.asarray(c, dtype=float).ravel() for c in control.tfdata(plant.system))
    num = np.trim_zeros(num, "f")
    extra = order - (len(den) - 1)
    lead = den[0]
    den = np.concatenate([den, np.zeros(extra)]) / lead
    num = np.concatenate([num, np.zeros(extra)]) / lead
    num = np.concatenate([np.zeros(order + 1 - len(num)), num])
    a = np.zeros((order, order))
    a[0] = -den[1:]
    a[1:, :-1] = np.eye(order - 1)
    b = np.zeros((order, 1))
    b[0, 0] = 1.0
    c = (num[1:] - num[0] * den[1:]).reshape(1, order)
    return a, b, c, np.array([[num[0]]])


@pytest.mark.parametrize(
    "fields",
    [PAPER, SECOND_ORDER, FOPDT, dict(num=[0.3, -0.2, 0.05], den=[2.0, -1.0, 0.2, 0.0])],
    ids=["paper", "2nd", "fopdt", "zeros"],
)
def test_the_companion_realisation_is_the_canonical_form_to_the_last_bit(fields):
    plant = PlantSpec(**fields)
    family = PlantRandomization(gain=(0.8, 1.2), time_constant=(0.7, 1.3), delay=(0, 2))
    order = max(len(plant.perturbed(**c).den) - 1 for c in family.corners())
    drawn = family.sample(plant, 20, torch.Generator().manual_seed(0))
    for member in [plant, *drawn]:
        for states in (order, order + 2):
            matrices = companion(member, states)
            for got, expected in zip(matrices, canonical_form(member, states), strict=True):
                assert got.dtype == expected.dtype == np.float64
                assert got.shape == expected.shape
                assert got.tobytes() == expected.tobytes()


def test_random_steps_have_sizes_and_samples_in_their_ranges(paper_plant):
    def plant(**steps) -> LTIPlant:
        disturbances = Disturbances(**steps)
        return LTIPlant(
            paper_plant, SETPOINTS, horizon=50, batch_size=(256,), seed=0, disturbances=disturbances
        )

    output = plant(random_output_step=0.5)
    steps = rollout_with_inputs(output, torch.zeros(256, 50, 1))
    size, start = output._steps[:, 0], output._steps[:, 1]
    assert size.abs().max() <= 0.5 and size.std() > 0.2  # uniform on [-0.5, 0.5]
    assert start.min() >= 0 and start.max() <= 49
    y = torch.stack([td["next", "y_true"][:, 0] for td in steps], -1)  # y_1 … y_50
    samples = torch.arange(1, 51)
    expected = size.unsqueeze(-1) * (samples >= start.unsqueeze(-1))
    torch.testing.assert_close(y, expected)  # u = 0: the output step alone
    load = plant(random_input_step=2.0)
    steps = rollout_with_inputs(load, torch.zeros(256, 50, 1))
    size, start = load._steps[:, 2], load._steps[:, 3].long()
    assert size.abs().max() <= 2.0 and size.std() > 0.8
    y = torch.stack([td["next", "y_true"][:, 0] for td in steps], -1)
    first = y.gather(-1, (start + 2).clamp(max=49).unsqueeze(-1)).squeeze(-1)
    reached = start + 2 <= 49
    # the load enters with the move of its sample and reaches y three samples later
    torch.testing.assert_close(first[reached], 0.05 * size[reached])
    assert (y.gather(-1, (start + 1).clamp(max=49).unsqueeze(-1)).squeeze(-1)[reached] == 0).all()


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        (dict(noise_std=-0.1), "noise_std must be >= 0"),
        (dict(output_step=float("nan")), "output_step must be a finite number"),
        (dict(output_step_time=2.5), "output_step_time must be an integer"),
        (dict(random_input_step=-1.0), "random_input_step must be >= 0"),
    ],
)
def test_disturbances_that_cannot_act_are_refused(fields, message):
    with pytest.raises(ValueError, match=message):
        Disturbances(**fields)


def test_training_disturbances_come_from_the_env_settings_and_evaluation_keeps_the_fixed_ones():
    from procrl.config import EnvSettings

    env = EnvSettings(
        num_envs=2,
        max_steps=50,
        noise_std=0.1,
        random_output_step=0.3,
        random_input_step=1.0,
    )
    drawn = Disturbances.from_env(env)
    assert drawn == Disturbances(noise_std=0.1, random_output_step=0.3, random_input_step=1.0)
    assert drawn.fixed == Disturbances(noise_std=0.1)  # training steps at random only
    assert not drawn.none and Disturbances().none
    # a step's sample alone (a protocol's disturbance_time with no size) acts on nothing
    assert Disturbances(output_step_time=100, input_step_time=5).none


def test_a_run_config_that_names_the_plant_in_lti_still_builds_it():
    """A run config may name its plant ``procrl.plant.lti.PlantSpec``: it still builds."""
    from omegaconf import OmegaConf

    from procrl.config import build
    from procrl.plant.spec import PlantSpec as Spec

    node = OmegaConf.create({"_target_": "procrl.plant.lti.PlantSpec", **PAPER})
    built = build(node)
    assert type(built) is Spec and built.steady_state_gain == pytest.approx(0.05 / 0.14)
