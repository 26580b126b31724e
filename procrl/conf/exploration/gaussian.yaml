# Additive Gaussian noise on u, sigma as a fraction of u_max - u_min, annealed linearly
# over the run's train.total_frames.
defaults:
  - gaussian_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.rl.agents.make_gaussian_exploration
_partial_: true
sigma_init: 0.05        # std at the start [fraction of u_max - u_min], >= sigma_end
sigma_end: 0.005        # std at the run's end [fraction of u_max - u_min], >= 0
