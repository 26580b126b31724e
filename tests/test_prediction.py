"""The internal model's prediction over its dead time (``structure.predict``): against
hand-computed ones on the paper plant, a fractional dead time, the column's per-output
dead times and the reactor's model."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from conftest import CSTR_FIELDS, PAPER, WOOD_BERRY
from procrl.identification.models import LagModel
from procrl.plant.lti import PlantSpec
from procrl.plant.mimo import TransferMatrix
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl_runtime import model_from_dict

PREDICT = StructureSpec(predict=True)
INPUTS = np.random.default_rng(0).uniform(-10.0, 30.0, 40)


def test_the_paper_plant_is_predicted_two_samples_ahead_as_by_hand():
    """``y_{t+1} = 0.86 y_t + 0.05 u_{t-2}``: the input chosen at t first moves y_{t+3},
    so ``ŷ(t+2|t) = 0.86² ŷ_t + 0.86 · 0.05 u_{t-2} + 0.05 u_{t-1}``."""
    model = make_internal_model(PlantSpec(**PAPER), PREDICT)
    assert model.horizon == 2
    y, u = [0.0], [0.0, 0.0]  # ŷ_0 = 0; u_{-2} = u_{-1} = 0: at rest
    model.reset()
    for t, u_t in enumerate(INPUTS):
        by_hand = 0.86**2 * y[t] + 0.86 * 0.05 * u[-2] + 0.05 * u[-1]
        assert model.y_model == pytest.approx(y[t], abs=1e-12)
        assert model.y_predicted == pytest.approx(by_hand, abs=1e-12)
        model.hold(u_t)
        y.append(0.86 * y[t] + 0.05 * u[-2])
        u.append(u_t)


def test_the_error_is_the_smith_predictors_and_the_trim_is_unchanged():
    """``ê = sp - ŷ(t+h|t) - (y - ŷ) + z``: the measured output corrected by what the
    model still has on its way; the trim integrates ``sp - y`` as without prediction."""
    now = make_internal_model(PlantSpec(**PAPER), StructureSpec(predict=False))
    ahead = make_internal_model(PlantSpec(**PAPER), PREDICT)
    for t, u_t in enumerate(INPUTS[:20]):
        y, setpoint = 0.3 * t - 1.0, 3.0  # a plant off its model: a mismatch y - ŷ
        (y_now, e_now), (y_ahead, e_ahead) = (
            m.features(y=y, setpoint=setpoint) for m in (now, ahead)
        )
        assert y_now == pytest.approx(now.y_model) and y_ahead == pytest.approx(ahead.y_predicted)
        expected = setpoint - ahead.y_predicted - (y - ahead.y_model) + ahead.trim
        assert e_ahead == pytest.approx(expected, abs=1e-12)
        assert e_ahead - e_now == pytest.approx(y_now - y_ahead, abs=1e-12)
        for m in (now, ahead):
            m.advance(y=y, setpoint=setpoint, u=float(np.clip(u_t, -10, 30)))
        assert ahead.trim == now.trim


@pytest.mark.parametrize(("dead_time", "horizon"), [(0.0, 0), (2.5, 2), (4.5, 4), (8.0, 8)])
def test_a_fractional_dead_time_is_predicted_up_to_its_whole_samples(dead_time, horizon):
    """An FOPDT sampled with a dead time between samples: the prediction reaches the
    last output the applied inputs decide alone, whatever comes next."""
    num, den, delay = LagModel(
        gain=0.8, time_constants=(12.0,), dead_time=dead_time, dt=1.0
    ).discrete()
    plant = PlantSpec(num=list(num[1:]), den=list(den), dt=1.0, delay=delay, u_min=-50, u_max=50)
    model = make_internal_model(plant, PREDICT)
    assert model.horizon == horizon
    for u_t in INPUTS[:25]:
        model.hold(u_t)
    predicted = model.y_predicted
    for future in (np.zeros(horizon), np.full(horizon, 40.0), INPUTS[:horizon]):
        ahead = copy.deepcopy(model)
        for u_t in future:
            ahead.hold(u_t)
        assert ahead.y_model == pytest.approx(predicted, abs=1e-9)


def test_each_output_of_the_column_is_predicted_over_its_own_dead_time():
    """The column's paired channels have 1 (xD from R) and 3 (xB from S) samples of dead
    time: each output's prediction is the model that many samples ahead with the inputs
    held, and the paired input's next moves do not change it."""
    model = make_internal_model(TransferMatrix(**WOOD_BERRY), PREDICT)
    assert model.horizon == [1, 3]
    rng = np.random.default_rng(1)
    for _ in range(30):
        model.hold(rng.uniform(-1, 1, 2))
    predicted = model.y_predicted
    for output, horizon in enumerate(model.horizon):
        held = copy.deepcopy(model)
        for _ in range(horizon):
            held.hold(model.u_last)
        assert held.y_model[output] == pytest.approx(predicted[output], abs=1e-12)
        moved = copy.deepcopy(model)
        for _ in range(horizon):  # the paired input moves, the other holds
            u = model.u_last.copy()
            u[output] = rng.uniform(-1, 1)
            moved.hold(u)
        assert moved.y_model[output] == pytest.approx(predicted[output], abs=1e-12)
    assert model_from_dict(model.as_dict()).horizon == [1, 3]


def test_the_reactor_acts_at_once_so_its_prediction_is_its_output_now():
    """The reactor's right-hand side takes the coolant temperature without delay: no
    input is in flight, and the nonlinear model's prediction is its state now."""
    from procrl.plant.cstr import cstr
    from procrl.plant.ode import ODESpec

    spec = ODESpec(**CSTR_FIELDS, rhs=cstr)
    structure = StructureSpec(predict=True, model="nonlinear")
    model = make_internal_model(spec, structure)
    plain = make_internal_model(spec, StructureSpec(model="nonlinear", predict=False))
    assert model.horizon == [0]
    for u in (300.0, 301.5, 299.0):
        for m in (model, plain):
            m.hold([u])
        y = model.y_model + 0.01
        for got, expected in zip(
            model.features(y=y, setpoint=[0.88]), plain.features(y=y, setpoint=[0.88]), strict=True
        ):
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)
    assert model_from_dict(model.as_dict()).predict


def test_predict_must_be_a_boolean():
    with pytest.raises(ValueError, match=r"structure\.predict must be true or false, got 'yes'"):
        StructureSpec(predict="yes")


def test_the_default_window_holds_what_the_plant_s_dead_time_needs():
    """``state.d_a=null``: every input in flight without the prediction (the paper
    plant's 2, a fractional 4.5 samples' 5, the column's longest channel's 7), the
    paper's 2 with it (the prediction holds them); a number given is kept."""
    from procrl.plant.build import window_inputs

    num, den, delay = LagModel(gain=0.8, time_constants=(15.0,), dead_time=4.5, dt=1.0).discrete()
    fopdt = PlantSpec(num=list(num[1:]), den=list(den), dt=1.0, delay=delay, u_min=-40, u_max=60)
    paper, column = PlantSpec(**PAPER), TransferMatrix(**WOOD_BERRY)
    plain = StructureSpec(predict=False)
    for plant, without, predicted in ((paper, 2, 2), (fopdt, 5, 2), (column, 7, 7)):
        assert window_inputs(None, plant, None) == without
        assert window_inputs(None, plant, make_internal_model(plant, plain)) == without
        assert window_inputs(None, plant, make_internal_model(plant, PREDICT)) == predicted
    assert window_inputs(6, fopdt, make_internal_model(fopdt, PREDICT)) == 6
    assert window_inputs(0, paper, None) == 0


def test_evaluate_keeps_the_trained_prediction_unless_the_command_line_sets_it():
    """``procrl.evaluate structure=internal_model structure.mismatch_filter=2`` on an actor
    trained on the prediction: its window is the prediction's, as in training."""
    from omegaconf import OmegaConf

    from procrl.reports.evaluate import _keeping_prediction

    node = OmegaConf.create({"kind": "internal_model", "trim_gain": 0.05, "predict": False})
    trained = make_internal_model(PlantSpec(**PAPER), PREDICT)
    assert _keeping_prediction(node, trained, ["structure.mismatch_filter=2"]).predict is True
    assert _keeping_prediction(node, trained, ["structure.predict=false"]).predict is False
    assert _keeping_prediction(node, None, []).predict is False  # the actor alone
    alone = OmegaConf.create({"kind": "none"})
    assert "predict" not in _keeping_prediction(alone, trained, [])
    assert node.predict is False  # the config given is not changed
