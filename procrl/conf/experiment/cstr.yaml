# @package _global_
defaults:
  - override /recipe: full  # the recipe its results were measured with
  - override /structure: internal_model_full  # the structure's keys beyond the default's
  - override /plant: cstr
  - override /setpoint: steps
# The exothermic CSTR (plant=cstr): Ca tracked in [0.85, 0.91] mol/L (steady states
# over Tc in [295, 302] K reach 0.835–0.927), two random set-point changes an episode,
# T measured, the actor inside the internal-model structure with the reactor's own
# right-hand side beside it (structure.model=nonlinear) and the model's T in its window
# (model_aux: a feed upset then reaches the actor through the error alone), trained
# inside a trim band of 0.02 and shipped inside one of 0.1 (in units of y_scale:
# 0.0002 and 0.001 mol/L) that removes an upset's offset five times faster
# (docs/experiments.md, *The reactor: its nonlinear model and its feed upsets*).
setpoint:
  low: 0.85
  high: 0.91
  changes: 2
structure:
  model: nonlinear
  model_aux: true
  trim_band: 0.1
  training_trim_band: 0.02
