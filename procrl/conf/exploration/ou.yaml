# Ornstein-Uhlenbeck noise (temporally correlated), restarted at each episode.
defaults:
  - ou_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.rl.agents.make_ou_exploration
_partial_: true
sigma: 0.1              # noise scale of the process [fraction of u_max - u_min], >= 0
theta: 0.15             # mean reversion per sample (larger: less correlated)
eps_end: 0.1            # factor on the noise after annealing_frames (it starts at 1)
annealing_frames: ${train.total_frames}  # frames of the linear anneal (>= 1); the whole run
