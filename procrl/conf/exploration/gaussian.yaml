# Additive Gaussian noise on u, sigma as a fraction of u_max - u_min, annealed linearly.
defaults:
  - gaussian_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.rl.agents.make_gaussian_exploration
_partial_: true
sigma_init: 0.05
sigma_end: 0.005
annealing_frames: ${train.total_frames}
