# The paper: one integer set-point drawn uniformly from {0, …, 5} per episode.
defaults:
  - schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.plant.setpoints.PiecewiseConstantSetpoints
low: 0.0
high: 5.0
integer: true
changes: 0      # set-point changes within an episode
