# The paper: one integer set-point drawn uniformly from {0, …, 5} per episode.
defaults:
  - constant_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.plant.setpoints.PiecewiseConstantSetpoints
low: 0.0        # lowest set-point [y unit]
high: 5.0       # highest set-point [y unit] (>= low)
integer: true   # integers in {ceil(low), …, floor(high)}; false: reals in [low, high]
