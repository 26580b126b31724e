# Piecewise-constant: real set-points in [low, high] with `changes` random jumps per episode.
defaults:
  - steps_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.plant.setpoints.PiecewiseConstantSetpoints
low: 0.0        # lowest set-point [y unit]
high: 5.0       # highest set-point [y unit] (>= low)
integer: false  # reals in [low, high]; true: integers in {ceil(low), …, floor(high)}
changes: 3      # set-point changes within an episode (>= 0)
min_hold: 20    # no change in the first min_hold samples (and between changes)
