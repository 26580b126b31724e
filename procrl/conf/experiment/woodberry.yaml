# @package _global_
defaults:
  - override /recipe: full  # the recipe its results were measured with
  - override /plant: woodberry
  - override /setpoint: steps
# The Wood–Berry column (plant=woodberry): both compositions tracked, each set-point
# drawn in [-1, 1] mol % with two random changes an episode (one output may step while
# the other is held), the actor inside the internal-model structure (the column's own
# state space beside it, a trim per output). The reward is the paper's in the plant's scales
# (plant.y_scale, plant.u_scale). The window is longer than the paper's: with
# d_y = d_a = 2 the inputs still on their way through the dead times are hidden from the
# networks (docs/experiments.md, *Wood–Berry: the window*).
setpoint:
  low: -1.0
  high: 1.0
  changes: 2
state:  # the window spans the longest dead time (7 samples, xB from the reflux)
  d_y: 7
  d_a: 7
structure:  # and each output sees its model predicted over its paired dead time (1, 3)
  predict: true
