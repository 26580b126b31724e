# Piecewise-constant: real set-points in [low, high] with `changes` random jumps per episode.
defaults:
  - schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.plant.setpoints.PiecewiseConstantSetpoints
low: 0.0
high: 5.0
integer: false
changes: 3
min_hold: 20    # no change in the first min_hold samples (and between changes)
