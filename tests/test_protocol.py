"""The evaluation protocols are defined once and read everywhere."""

from __future__ import annotations

import dataclasses

import pytest

from procrl.plant.protocol import (
    EVAL_ALPHA,
    TEST,
    TEST_SETPOINTS,
    VALIDATION,
    Protocol,
    tuning_setpoints,
)


def test_the_public_test_and_validation_protocols():
    assert TEST.setpoints == [1.0, 2.0, 3.0, 4.0, 5.0, 0.5, 2.5, 4.5] == list(TEST_SETPOINTS)
    assert VALIDATION.setpoints == [1.0, 2.0, 3.0, 4.0, 5.0]
    for protocol in (TEST, VALIDATION):
        assert protocol.steps == 200 and protocol.alpha == list(EVAL_ALPHA) == [0.01, 0.005]
        assert protocol.noise_std == 0 and protocol.disturbance_size == 0
    assert [TEST.setpoints[e] for e in TEST.figure_episodes] == [1.0, 3.0, 5.0, 2.5]


def test_the_pi_is_tuned_on_the_integers_of_the_training_range():
    assert tuning_setpoints(0.0, 5.0) == (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
    assert tuning_setpoints(0.5, 2.5) == (1.0, 2.0)
    assert tuning_setpoints(0.2, 0.7) == (0.2, 0.7)  # no integer inside: the ends
    assert tuning_setpoints(None, None) == (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"setpoints": []}, "protocol.setpoints"),
        ({"steps": 0}, "protocol.steps"),
        ({"hold": 1.5}, "protocol.hold"),
        ({"noise_std": -1.0}, "protocol.noise_std"),
    ],
)
def test_a_bad_protocol_is_refused(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(TEST, **change)


def test_figure_episodes_are_those_the_protocol_has():
    assert Protocol(setpoints=[1.0, 2.0]).figure_episodes == [0]
    assert Protocol(setpoints=[[1.0, 2.0]], figure_episodes=[5]).figure_episodes == [0]
