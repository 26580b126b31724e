"""Set-point schedules: ranges, integers, changes within an episode."""

from __future__ import annotations

import pytest
import torch

from procrl.plant.setpoints import FixedSetpoints, PiecewiseConstantSetpoints, SetpointSequences


def draw(schedule, batch=(500,), length=200):
    return schedule.sample(torch.Size(batch), length, 1, torch.Generator().manual_seed(0))


def test_paper_schedule_draws_every_integer_from_zero_to_five_and_holds_it():
    sp = draw(PiecewiseConstantSetpoints(0, 5, integer=True))
    assert sp.shape == (500, 200, 1)
    assert set(sp.unique().tolist()) == {0.0, 1.0, 2.0, 3.0, 4.0, 5.0}
    assert torch.all(sp == sp[:, :1])


def test_uniform_schedule_stays_in_range_and_is_real_valued():
    sp = draw(PiecewiseConstantSetpoints(1.0, 3.0))
    assert sp.min() >= 1.0 and sp.max() <= 3.0
    assert (sp != sp.round()).any()


def test_piecewise_schedule_changes_at_most_changes_times_after_min_hold():
    sp = draw(PiecewiseConstantSetpoints(0, 5, changes=3, min_hold=20))[..., 0]
    jumps = (sp[:, 1:] != sp[:, :-1]).sum(-1)
    assert jumps.max() <= 3 and jumps.float().mean() > 2.5
    assert torch.all(sp[:, :20] == sp[:, :1])


def test_fixed_setpoints_give_copy_i_value_i_and_refuse_a_wrong_batch():
    sp = draw(FixedSetpoints([1.0, 2.5]), batch=(2,), length=5)
    assert sp[:, :, 0].tolist() == [[1.0] * 5, [2.5] * 5]
    with pytest.raises(ValueError, match="num_envs=2"):
        draw(FixedSetpoints([1.0, 2.5]), batch=(3,))


@pytest.mark.parametrize(
    "kwargs", [dict(low=3, high=1), dict(low=0.2, high=0.8, integer=True), dict(changes=-1)]
)
def test_bad_schedule_is_refused(kwargs):
    with pytest.raises(ValueError, match="setpoint"):
        PiecewiseConstantSetpoints(**kwargs)


def test_sequences_hold_each_value_then_keep_the_last():
    schedule = SetpointSequences([[1.0, 4.0, 2.0], [3.0, 0.5]], hold=3)
    sp = draw(schedule, batch=(2,), length=10)[..., 0]
    assert sp[0].tolist() == [1.0] * 3 + [4.0] * 3 + [2.0] * 4
    assert sp[1].tolist() == [3.0] * 3 + [0.5] * 7
    with pytest.raises(ValueError, match="hold"):
        SetpointSequences([[1.0]], hold=0)
