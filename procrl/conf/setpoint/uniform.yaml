# One real set-point drawn uniformly from [low, high] per episode.
_target_: procrl.plant.setpoints.PiecewiseConstantSetpoints
low: 0.0
high: 5.0
integer: false
changes: 0
min_hold: 20
