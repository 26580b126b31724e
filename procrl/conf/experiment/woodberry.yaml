# @package _global_
defaults:
  - override /plant: woodberry
  - override /setpoint: steps
  - override /structure: none
# The Wood–Berry column (plant=woodberry): both compositions tracked, each set-point
# drawn in [-1, 1] mol % with two random changes an episode (one output may step while
# the other is held), the actor alone. The reward is the paper's in the plant's scales
# (plant.y_scale, plant.u_scale).
setpoint:
  low: -1.0
  high: 1.0
  changes: 2
train:
  baselines: false  # the PI and optimum baselines take a SISO transfer function
