# Piecewise-constant: real set-points in [low, high] with `changes` random jumps per episode.
_target_: procrl.plant.setpoints.PiecewiseConstantSetpoints
low: 0.0
high: 5.0
integer: false
changes: 3
min_hold: 20
