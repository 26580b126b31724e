# One real set-point drawn uniformly from [low, high] per episode.
defaults:
  - schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.plant.setpoints.PiecewiseConstantSetpoints
low: 0.0
high: 5.0
integer: false
changes: 0
