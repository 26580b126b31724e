# The paper: one integer set-point drawn uniformly from {0, …, 5} per episode.
_target_: procrl.plant.setpoints.PiecewiseConstantSetpoints
low: 0.0
high: 5.0
integer: true
changes: 0      # set-point changes within an episode
min_hold: 20    # no change in the first min_hold samples
