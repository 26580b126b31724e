# @package _global_
defaults:
  - override /plant: cstr
  - override /setpoint: steps
# The exothermic CSTR (plant=cstr): Ca tracked in [0.85, 0.91] mol/L (steady states
# over Tc in [295, 302] K reach 0.835–0.927), two random set-point changes an episode,
# T measured, the actor inside the internal-model structure (the reactor's
# linearisation at its start beside it, docs/experiments.md).
setpoint:
  low: 0.85
  high: 0.91
  changes: 2
