"""The per-sample rules of a deployed loop (procrl_runtime.supervisor) and the PI's tracking.

One fresh velocity actor is made to step exactly like a PI (``start_from_pi`` and zero
last-layer weights) and exported once per module, from a run directory that carries the
training set-points and the tuned PI; with it every input the supervisor returns has a
closed form. A handmade graph that answers NaN drives the non-finite controller rule.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from onnx import TensorProto, helper

from conftest import PAPER
from procrl.deploy.export import export
from procrl.files import BEST_FILE, CONFIG_FILE, METRICS_FILE
from procrl.plant.lti import PlantSpec
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl.rl.controller import Controller
from procrl.rl.networks import Dims, NetworkSpec
from procrl_runtime import FORMAT, ONNX_FILE, TRACKING_SAMPLES, OnnxController, PIController
from procrl_runtime.supervisor import Decision, Reading, Supervisor

KP, KI = 2.0, 0.5  # the PI the actor steps like, and the run's tuned PI
U_MIN, U_MAX = -10.0, 30.0
SETPOINTS = (0.0, 5.0)  # the run's training set-points
TRAINED = (-0.5, 5.5)  # the default trained_range: SETPOINTS widened by 10 % each side
Y_RANGE = (-10.0, 20.0)
TOLERANCE = 1e-5  # |u_onnx - u_closed_form| [u unit]: float32 rounding
NAN, INF = float("nan"), float("inf")

NO_VALUE = [  # readings that give no usable value, and the event they log
    (Reading(problem="read_timeout"), "read_timeout"),
    (Reading(y=1.0, setpoint=3.0, problem="disconnected"), "disconnected"),
    (Reading(y=None, setpoint=3.0), "y_nonfinite"),
    (Reading(y=NAN, setpoint=3.0), "y_nonfinite"),
    (Reading(y=INF, setpoint=3.0), "y_nonfinite"),
    (Reading(y=-INF, setpoint=3.0), "y_nonfinite"),
    (Reading(y=1.0, setpoint=NAN), "setpoint_nonfinite"),
    (Reading(y=1.0, setpoint=None), "setpoint_nonfinite"),
]
FAULTS = [  # finite outputs outside Y_RANGE: sensor faults
    (Reading(y=25.0, setpoint=3.0), "y_out_of_range"),
    (Reading(y=-10.5, setpoint=3.0), "y_out_of_range"),
    (Reading(y=1e300, setpoint=3.0), "y_out_of_range"),
]
HOLDS = NO_VALUE + FAULTS


def hold_id(case: tuple[Reading, str]) -> str:
    reading, event = case
    return f"{event}-{reading.problem or reading.y}-{reading.setpoint}"


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A run directory with a PI-equivalent velocity actor, its training set-points and
    tuned PI (written before exporting, so the file carries them) and controller.onnx."""
    directory = tmp_path_factory.mktemp("pi-actor")
    torch.manual_seed(0)
    spec = NetworkSpec(hidden_size=8, actor="velocity")
    dims = Dims(3, n_features=2, d_a=2, n_u=1, u_min=U_MIN, u_max=U_MAX, y_scale=5.0)
    actor = spec.make_actor(dims)
    actor.start_from_pi(KP, KI)
    last = [m for m in actor.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
    Controller(actor, spec, dims, {"frames": 0}).save(directory / BEST_FILE)
    (directory / METRICS_FILE).write_text(
        json.dumps({"comparison": {"pi_gains": {"kp": KP, "ki": KI}}})
    )
    (directory / CONFIG_FILE).write_text(
        f"setpoint:\n  low: {SETPOINTS[0]}\n  high: {SETPOINTS[1]}\n"
    )
    path, worst = export(directory)
    assert path == directory / ONNX_FILE and worst < 1e-4
    return directory


@pytest.fixture
def controller(run) -> OnnxController:
    return OnnxController.load(run)


@pytest.fixture
def reference(run) -> OnnxController:
    """A second copy, stepped alone: what the controller gives without the supervisor."""
    return OnnxController.load(run)


def supervisor(controller: OnnxController, **options) -> Supervisor:
    """The supervisor with the file's set-points and tuned PI and ``Y_RANGE``."""
    defaults = {"y_range": Y_RANGE, "setpoint_range": controller.setpoint_range}
    if options.get("fallback") == "pi":
        defaults["pi"] = controller.tuned_pi()
    return Supervisor(controller, **{**defaults, **options})


def good(sup: Supervisor, y: float, setpoint: float = 3.0) -> Decision:
    """A good sample, written."""
    decision = sup.decide(Reading(y=y, setpoint=setpoint))
    sup.applied(True)
    return decision


def held(sup: Supervisor, reading: Reading) -> Decision:
    decision = sup.decide(reading)
    sup.applied(True)
    return decision


def pi_step(u_last: float, error: float, error_last: float) -> float:
    return min(max(u_last + KP * (error - error_last) + KI * error, U_MIN), U_MAX)


# --- the exported controller --------------------------------------------------------


def test_the_file_carries_the_training_setpoints_and_the_tuned_pi(controller):
    assert controller.setpoint_range == SETPOINTS
    assert controller.pi_gains == (KP, KI)
    pi = controller.tuned_pi()
    assert (pi.kp, pi.ki, pi.u_min, pi.u_max) == (KP, KI, U_MIN, U_MAX)
    assert (controller.u_min, controller.u_max) == (U_MIN, U_MAX)


def test_the_actor_steps_like_the_pi_it_was_started_from(controller):
    """The premise of the closed forms below, saturation included."""
    pi = PIController(KP, KI, U_MIN, U_MAX)
    controller.reset()
    for y, setpoint in [(0.0, 3.0), (0.5, 3.0), (2.0, 3.0), (-1.0, 5.0), (-9.0, 5.0), (4.0, 0.0)]:
        expected = pi.step(y=y, setpoint=setpoint)
        assert controller.step(y=y, setpoint=setpoint) == pytest.approx(expected, abs=TOLERANCE)


# --- good samples -----------------------------------------------------------------------


def test_good_samples_get_the_controllers_own_input(controller, reference):
    sup = supervisor(controller, start="rest")
    reference.reset()
    for y, setpoint in [(0.0, 3.0), (0.4, 3.0), (1.1, 3.0), (2.5, 4.0), (3.9, 4.0)]:
        decision = good(sup, y, setpoint)
        assert decision.source == "rl" and decision.status == "ok" and decision.events == []
        assert decision.setpoint == setpoint
        assert decision.u == reference.step(y=y, setpoint=setpoint)
        assert sup.u_applied == decision.u


# --- holds ------------------------------------------------------------------------------


@pytest.mark.parametrize("case", HOLDS, ids=hold_id)
def test_no_usable_value_holds_the_applied_input(controller, case):
    reading, event = case
    sup = supervisor(controller, start="rest")
    good(sup, 0.0)
    u_applied = good(sup, 1.0).u
    decision = held(sup, reading)
    assert decision.source == "hold" and event in decision.events
    assert decision.u == decision.u_before == u_applied == sup.u_applied
    assert decision.status == ";".join(decision.events) != "ok"


@pytest.mark.parametrize("case", HOLDS, ids=hold_id)
def test_before_anything_was_applied_a_hold_writes_nothing(controller, case):
    reading, event = case
    sup = supervisor(controller)
    decision = held(sup, reading)
    assert decision.u is None and decision.u_before is None and decision.source == "hold"
    assert event in decision.events and sup.u_applied is None


@pytest.mark.parametrize("case", FAULTS, ids=hold_id)
def test_an_output_outside_y_range_is_held_even_with_the_pi_fallback(controller, case):
    reading, event = case
    sup = supervisor(controller, fallback="pi", u_start=4.0)
    decision = held(sup, reading)
    assert decision.source == "hold" and decision.events == [event]
    assert decision.u == 4.0


@pytest.mark.parametrize("case", HOLDS, ids=hold_id)
def test_after_a_hold_the_next_good_sample_resumes_without_a_bump(controller, case):
    """The window restarts at the current sample: no proportional term, u_held + k_i e;
    then the controller goes on as the PI from there."""
    reading, _ = case
    sup = supervisor(controller, start="rest")
    good(sup, 0.0)
    u_held = good(sup, 1.5).u
    held(sup, reading)
    decision = good(sup, 2.0)
    assert decision.source == "rl" and decision.events == ["resumed"]
    assert decision.u_before == u_held
    assert decision.u == pytest.approx(u_held + KI * (3.0 - 2.0), abs=TOLERANCE)
    after = good(sup, 2.6)
    assert after.events == [] and after.source == "rl"
    assert after.u == pytest.approx(pi_step(decision.u, 0.4, 1.0), abs=TOLERANCE)


def test_after_several_holds_the_resume_is_from_the_input_still_applied(controller):
    sup = supervisor(controller, start="rest")
    u_held = good(sup, 0.5).u
    for reading, _ in HOLDS:
        assert held(sup, reading).u == u_held
    decision = good(sup, 4.0, 1.0)
    assert decision.events == ["resumed"]
    assert decision.u == pytest.approx(u_held + KI * (1.0 - 4.0), abs=TOLERANCE)


# --- set-points -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("setpoint", "clipped"), [(7.0, 5.0), (5.0001, 5.0), (-2.0, 0.0), (1e12, 5.0)]
)
def test_a_setpoint_outside_the_trained_ones_is_clipped_to_the_bound(
    controller, reference, setpoint, clipped
):
    sup = supervisor(controller, start="rest")
    reference.reset()
    for y in (0.0, 1.0, 2.0):
        decision = good(sup, y, setpoint)
        assert decision.source == "rl" and decision.events == ["setpoint_clipped"]
        assert decision.setpoint == clipped
        assert decision.u == reference.step(y=y, setpoint=clipped)


@pytest.mark.parametrize("setpoint", [0.0, 5.0, 2.5])
def test_a_setpoint_inside_the_range_bounds_included_is_not_clipped(controller, setpoint):
    decision = good(supervisor(controller, start="rest"), 1.0, setpoint)
    assert decision.events == [] and decision.setpoint == setpoint


# --- writes -----------------------------------------------------------------------------


def test_a_failed_write_keeps_the_applied_input_and_the_next_sample_resumes_from_it(
    controller,
):
    sup = supervisor(controller, start="rest")
    good(sup, 0.0)
    u_applied = good(sup, 1.0).u
    lost = sup.decide(Reading(y=1.5, setpoint=3.0))
    assert lost.u != u_applied
    sup.applied(False)
    assert "write_failed" in lost.events and lost.status == "write_failed"
    assert sup.u_applied == u_applied
    decision = good(sup, 1.8)
    assert decision.events == ["resumed"] and decision.u_before == u_applied
    assert decision.u == pytest.approx(u_applied + KI * (3.0 - 1.8), abs=TOLERANCE)


def test_a_failed_write_of_nothing_logs_nothing(controller):
    sup = supervisor(controller)
    decision = sup.decide(Reading(problem="read_timeout"))
    sup.applied(False)
    assert decision.events == ["read_timeout"] and sup.u_applied is None


def test_applied_without_a_decision_changes_nothing(controller):
    sup = supervisor(controller, u_start=2.0)
    sup.applied(True)
    sup.applied(False)
    assert sup.u_applied == 2.0


# --- the PI fallback --------------------------------------------------------------------


def test_outside_the_trained_outputs_the_pi_acts_and_hands_back_without_a_bump(controller):
    sup = supervisor(controller, fallback="pi", start="rest")
    assert sup.trained_range == pytest.approx(TRAINED)
    good(sup, 0.0)
    u_rl = good(sup, 2.0).u  # e = 1
    first = good(sup, 6.5)  # e = -3.5, the previous error 1
    assert first.source == "pi" and first.events == ["y_outside_training"]
    assert first.u == pytest.approx(u_rl + KP * (-3.5 - 1.0) + KI * -3.5, abs=1e-12)
    second = good(sup, 6.0)  # e = -3
    assert second.source == "pi" and second.u_before == first.u
    assert second.u == pytest.approx(first.u + KP * 0.5 + KI * -3.0, abs=1e-12)
    back = good(sup, 5.0)  # inside again
    assert back.source == "rl" and back.events == ["resumed"]
    assert back.u == pytest.approx(second.u + KI * (3.0 - 5.0), abs=TOLERANCE)


@pytest.mark.parametrize("case", NO_VALUE, ids=hold_id)
def test_the_pi_after_a_sample_without_value_has_no_proportional_kick(controller, case):
    reading, _ = case
    sup = supervisor(controller, fallback="pi", u_start=6.0)
    good(sup, 1.0)
    u_held = sup.u_applied
    held(sup, reading)
    decision = good(sup, 9.0)  # e = -6, no previous error: the PI takes e itself
    assert decision.source == "pi" and decision.events == ["y_outside_training"]
    assert decision.u == pytest.approx(u_held + KI * -6.0, abs=1e-12)


def test_the_pi_from_the_first_sample_starts_at_u_start_without_a_kick(controller):
    sup = supervisor(controller, fallback="pi", u_start=12.0)
    decision = good(sup, -5.0)  # e = 8
    assert decision.source == "pi" and decision.u == pytest.approx(12.0 + KI * 8.0)


@pytest.mark.parametrize("case", FAULTS, ids=hold_id)
def test_the_pi_after_a_sensor_fault_has_no_proportional_kick(controller, case):
    reading, _ = case
    sup = supervisor(controller, fallback="pi", u_start=6.0)
    held(sup, reading)
    decision = good(sup, 7.0)  # e = -4
    assert decision.source == "pi"
    assert decision.u == pytest.approx(6.0 + KI * -4.0, abs=1e-12)


@pytest.mark.parametrize(
    ("y", "source"),
    [(TRAINED[1], "rl"), (TRAINED[0], "rl"), (5.51, "pi"), (-0.51, "pi"), (19.9, "pi")],
)
def test_the_pi_acts_only_outside_the_trained_outputs(controller, y, source):
    decision = good(supervisor(controller, fallback="pi", u_start=3.0), y)
    assert decision.source == source
    assert ("y_outside_training" in decision.events) == (source == "pi")


def test_an_explicit_trained_range_replaces_the_default(controller):
    sup = supervisor(controller, fallback="pi", trained_range=(1.0, 2.0), u_start=3.0)
    assert good(sup, 1.5).source == "rl"
    assert good(sup, 2.5).source == "pi"
    assert good(sup, 0.5).source == "pi"


def test_without_the_pi_fallback_the_controller_acts_outside_the_trained_outputs(controller):
    decision = good(supervisor(controller, u_start=3.0), 8.0)
    assert decision.source == "rl" and decision.events == ["resumed"]
    assert decision.u == pytest.approx(3.0 + KI * (3.0 - 8.0), abs=TOLERANCE)


# --- a controller that answers NaN --------------------------------------------------------


def sqrt_graph(path: Path) -> Path:
    """A procrl ONNX file whose u is ``sqrt(newest y)``: NaN for a negative output."""
    window_size = 2
    inputs = [helper.make_tensor_value_info("window", TensorProto.FLOAT, [1, window_size, 2])]
    inputs.append(helper.make_tensor_value_info("u_history", TensorProto.FLOAT, [1, 1, 1]))
    constants = [
        helper.make_tensor("starts", TensorProto.INT64, [3], [0, window_size - 1, 0]),
        helper.make_tensor("ends", TensorProto.INT64, [3], [1, window_size, 1]),
        helper.make_tensor("shape", TensorProto.INT64, [2], [1, 1]),
    ]
    nodes = [
        helper.make_node("Slice", ["window", "starts", "ends"], ["newest"]),
        helper.make_node("Reshape", ["newest", "shape"], ["flat"]),
        helper.make_node("Sqrt", ["flat"], ["u"]),
    ]
    output = helper.make_tensor_value_info("u", TensorProto.FLOAT, [1, 1])
    graph = helper.make_graph(nodes, "sqrt", inputs, [output], constants)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 20)])
    model.ir_version = 10
    dims = Dims(window=window_size, n_features=2, d_a=1, n_u=1, u_min=U_MIN, u_max=U_MAX)
    helper.set_model_props(
        model,
        {
            "procrl.format": FORMAT,
            "procrl.format_version": "1",
            "procrl.dims": json.dumps(dims.as_dict()),
            "procrl.window_padding": "same",
            "procrl.u_min": json.dumps(U_MIN),
            "procrl.u_max": json.dumps(U_MAX),
            "procrl.pi": json.dumps({"kp": KP, "ki": KI}),
        },
    )
    onnx.save(model, path)
    return path


@pytest.mark.parametrize(("fallback", "source"), [("hold", "hold"), ("pi", "pi")])
def test_a_non_finite_controller_input_is_held_or_replaced_by_the_pi(tmp_path, fallback, source):
    nan_controller = OnnxController.load(sqrt_graph(tmp_path / "sqrt.onnx"))
    sup = supervisor(
        nan_controller,
        setpoint_range=(0.0, 5.0),
        trained_range=Y_RANGE,
        fallback=fallback,
        start="rest",
    )
    assert good(sup, 4.0).u == 2.0  # sqrt(4)
    decision = good(sup, -1.0, 3.0)  # e = 4, the previous error -1
    assert decision.source == source and decision.events[-1] == "controller_nonfinite"
    expected = 2.0 if fallback == "hold" else pi_step(2.0, 4.0, -1.0)
    assert decision.u == pytest.approx(expected, abs=1e-12)
    assert math.isfinite(sup.u_applied)
    held = sup.u_applied
    back = good(sup, 9.0)  # resumed: the window all (9, -6), the held input written first
    assert back.source == "rl" and back.events == ["resumed"] and back.u == held
    later = good(sup, 9.0)  # then sqrt(9) with the difference decaying (output tracking)
    decay = math.exp(-1.0 / TRACKING_SAMPLES)
    assert later.u == pytest.approx(3.0 + (held - 3.0) * decay, abs=1e-9)


# --- starting -----------------------------------------------------------------------------


def test_start_rest_begins_as_a_training_episode(controller, reference):
    sup = supervisor(controller, start="rest", u_start=20.0)
    reference.reset()
    for y in (1.0, 1.2, 1.5):
        decision = good(sup, y)
        assert decision.events == [] and decision.u == reference.step(y=y, setpoint=3.0)
    assert sup.trained_range == pytest.approx(TRAINED)


@pytest.mark.parametrize(
    ("u_start", "u_from"), [(4.0, 4.0), (50.0, U_MAX), (-20.0, U_MIN), (None, 0.0)]
)
def test_start_bumpless_resumes_at_the_plants_input(controller, u_start, u_from):
    sup = supervisor(controller, u_start=u_start)
    assert sup.u_applied == (None if u_start is None else u_from)
    decision = good(sup, 1.0)  # e = 2
    assert decision.events == ["resumed"] and decision.source == "rl"
    assert decision.u == pytest.approx(min(max(u_from + KI * 2.0, U_MIN), U_MAX), abs=TOLERANCE)


def test_a_non_finite_u_start_is_taken_as_unknown(controller):
    sup = supervisor(controller, u_start=NAN)
    assert sup.u_applied is None
    hold = held(sup, Reading(problem="read_timeout"))
    assert hold.u is None and hold.u_before is None  # nothing applied: nothing to write
    decision = good(sup, 1.0)  # e = 2, resumed from u = 0 as an unknown start is
    assert decision.source == "rl" and decision.events == ["resumed"]
    assert decision.u == pytest.approx(min(max(KI * 2.0, U_MIN), U_MAX), abs=TOLERANCE)


def test_start_bumpless_after_holds_still_resumes_at_u_start(controller):
    sup = supervisor(controller, u_start=4.0)
    assert held(sup, Reading(problem="read_timeout")).u == 4.0
    decision = good(sup, 1.0)
    assert decision.events == ["resumed"]
    assert decision.u == pytest.approx(4.0 + KI * 2.0, abs=TOLERANCE)


# --- the constructor ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"fallback": "pi", "pi": None}, "fallback=pi needs the tuned PI"),
        ({"fallback": "manual"}, "fallback='manual'"),
        ({"start": "cold"}, "start='cold'"),
        ({"y_range": (5.0, 1.0)}, r"y_range=\[5.0, 1.0\]"),
        ({"setpoint_range": (5.0, 0.0)}, r"setpoint_range=\[5.0, 0.0\]"),
        ({"trained_range": (2.0, 1.0)}, r"trained_range=\[2.0, 1.0\]"),
        ({"y_range": (0.0, NAN)}, r"y_range=\[0.0, nan\]"),
    ],
)
def test_bad_settings_are_refused_naming_the_value(controller, options, message):
    with pytest.raises(ValueError, match=message):
        supervisor(controller, **options)


# --- every input is finite, within the bounds ---------------------------------------------


@pytest.mark.parametrize("fallback", ["hold", "pi"])
@pytest.mark.parametrize("start", ["rest", "bumpless"])
def test_every_decision_is_nothing_or_a_finite_input_within_the_bounds(controller, fallback, start):
    rng = np.random.default_rng(1234)
    sup = supervisor(controller, fallback=fallback, start=start)
    odd = [NAN, INF, -INF, 1e300, -1e300, 1e20, -25.0, 40.0]
    sources = dict.fromkeys(("rl", "pi", "hold"), 0)
    for _ in range(2000):
        kind = rng.integers(6)
        if kind == 0:
            reading = Reading(problem=str(rng.choice(["read_timeout", "disconnected"])))
        else:
            y = float(rng.choice(odd)) if kind == 1 else float(rng.uniform(-12.0, 22.0))
            setpoint = float(rng.uniform(-1.0, 6.0))
            if kind == 2:
                setpoint = float(rng.choice([NAN, INF, -1e6, 1e6, 7.0, -3.0]))
            reading = Reading(y=y, setpoint=setpoint)
        u_before = sup.u_applied
        decision = sup.decide(reading)
        assert decision.u_before == u_before
        assert decision.u is None or (math.isfinite(decision.u) and U_MIN <= decision.u <= U_MAX), (
            reading,
            decision,
        )
        if decision.source == "hold":
            assert decision.u == u_before, (reading, decision)
        else:
            assert decision.u is not None, (reading, decision)
        if decision.setpoint is not None:
            assert SETPOINTS[0] <= decision.setpoint <= SETPOINTS[1]
        sources[decision.source] += 1
        written = bool(rng.random() < 0.9)
        sup.applied(written)
        assert sup.u_applied == (decision.u if written and decision.u is not None else u_before)
    assert sources["rl"] > 100 and sources["hold"] > 500
    assert (sources["pi"] > 100) == (fallback == "pi")


# --- the PI's tracking ----------------------------------------------------------------------


def test_pi_track_makes_the_next_step_continue_from_the_tracked_input_and_error():
    pi = PIController(KP, KI, U_MIN, U_MAX)
    pi.step(y=0.0, setpoint=3.0)
    pi.track(y=1.0, setpoint=3.0, u=12.0)  # e = 2 under another law
    assert pi.step(y=1.5, setpoint=3.0) == pytest.approx(12.0 + KP * (1.5 - 2.0) + KI * 1.5)
    pi.track(y=0.0, setpoint=0.0, u=99.0)  # beyond the bound: tracked as u_max
    assert pi.step(y=0.0, setpoint=0.0) == U_MAX
    pi.track(y=0.0, setpoint=0.0, u=-99.0)
    assert pi.step(y=-1.0, setpoint=0.0) == pytest.approx(U_MIN + KP + KI)


# --- the input the plant holds ------------------------------------------------------------


def test_the_input_the_plant_holds_is_the_one_to_continue_from(controller):
    """A restarted server or an operator moved u: the loop resumes from what it reads."""
    sup = supervisor(controller, start="rest", u_start=0.0)
    first = good(sup, 1.0)  # e = 2
    same = sup.decide(Reading(y=1.0, setpoint=3.0, u=first.u))  # the plant holds it
    sup.applied(True)
    assert same.events == [] and same.u_before == first.u
    moved = sup.decide(Reading(y=1.0, setpoint=3.0, u=4.0))
    sup.applied(True)
    assert moved.events == ["u_changed", "resumed"] and moved.u_before == 4.0
    assert moved.u == pytest.approx(4.0 + KI * 2.0, abs=TOLERANCE)  # bumpless from it
    assert sup.u_applied == moved.u


def test_a_read_input_within_rounding_of_the_written_one_is_the_same(controller):
    sup = supervisor(controller, start="rest", u_start=0.0)
    first = good(sup, 1.0)
    nearly = sup.decide(Reading(y=1.0, setpoint=3.0, u=first.u * (1 + 1e-8)))
    assert "u_changed" not in nearly.events and nearly.u_before == first.u


@pytest.mark.parametrize("u", [None, NAN, math.inf])
def test_an_unreadable_plant_input_changes_nothing(controller, u):
    sup = supervisor(controller, start="rest", u_start=2.0)
    decision = sup.decide(Reading(y=1.0, setpoint=3.0, u=u))
    assert decision.u_before == 2.0 and "u_changed" not in decision.events


# --- a controller inside the internal model ---------------------------------------------

PAPER_MODEL = make_internal_model(PlantSpec(**PAPER), StructureSpec())


@pytest.fixture(scope="module")
def model_run(tmp_path_factory, run) -> Path:
    """The same actor saved inside the paper plant's internal model, exported."""
    directory = tmp_path_factory.mktemp("pi-actor-in-model")
    ctrl = Controller.load(run)
    ctrl.model = copy.deepcopy(PAPER_MODEL)
    ctrl.save(directory / BEST_FILE)
    for name in (METRICS_FILE, CONFIG_FILE):
        shutil.copy(run / name, directory / name)
    export(directory)
    return directory


def test_a_sensor_fault_moves_the_model_on_the_held_input_and_resuming_keeps_it(model_run):
    ctrl = OnnxController.load(model_run)
    sup = supervisor(ctrl, start="rest")
    reference = copy.deepcopy(PAPER_MODEL)
    for y in (0.0, 0.0, 0.0, 0.6, 1.4):
        u = good(sup, y).u
        reference.advance(y=y, setpoint=3.0, u=u)
    trim = ctrl.model.trim
    assert trim == reference.trim != 0
    for _ in range(3):  # three samples of a sensor fault: the plant keeps u
        assert held(sup, Reading(y=25.0, setpoint=3.0)).u == u
        reference.hold(u)
    np.testing.assert_allclose(ctrl.model.x, reference.x, rtol=1e-12)
    assert ctrl.model.trim == trim  # no trustworthy error: the trim stays
    decision = good(sup, 2.0)
    assert "resumed" in decision.events
    reference.advance(y=2.0, setpoint=3.0, u=decision.u)
    np.testing.assert_allclose(ctrl.model.x, reference.x, rtol=1e-12)  # kept, not reset


def test_after_an_operators_move_the_model_restarts_at_rest_at_the_plants_input(model_run):
    ctrl = OnnxController.load(model_run)
    sup = supervisor(ctrl, start="rest")
    for y in (0.0, 0.0, 0.0, 0.6):
        good(sup, y)
    trim = ctrl.model.trim
    decision = sup.decide(Reading(y=1.0, setpoint=3.0, u=6.0))  # the operator set u = 6
    sup.applied(True)
    assert {"u_changed", "resumed"} <= set(decision.events)
    rest = copy.deepcopy(PAPER_MODEL)
    rest.rest(6.0, 1.0)
    rest.trim = trim
    rest.advance(y=1.0, setpoint=3.0, u=decision.u)
    np.testing.assert_allclose(ctrl.model.x, rest.x, rtol=1e-12)
    assert ctrl.model.trim == rest.trim


def test_a_bumpless_start_rests_the_model_at_the_input_the_plant_holds(model_run):
    ctrl = OnnxController.load(model_run)
    sup = supervisor(ctrl, u_start=8.0)
    decision = good(sup, 2.8)
    assert "resumed" in decision.events
    gain = PlantSpec(**PAPER).steady_state_gain
    # the window the actor saw: the model at rest at u = 8, e = sp - y (no trim yet)
    np.testing.assert_allclose(ctrl.state.window[0], [[gain * 8.0, 0.2]] * 3, rtol=1e-6)
