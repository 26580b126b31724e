# Ornstein-Uhlenbeck noise (temporally correlated), restarted at each episode.
defaults:
  - ou_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.rl.agents.make_ou_exploration
_partial_: true
sigma: 0.1
theta: 0.15
eps_end: 0.1
annealing_frames: ${train.total_frames}
