# Ornstein-Uhlenbeck noise (temporally correlated), restarted at each episode, annealed
# linearly over the run's train.total_frames.
defaults:
  - ou_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.rl.agents.make_ou_exploration
_partial_: true
sigma: 0.1              # noise scale of the process [fraction of u_max - u_min], >= 0
theta: 0.15             # mean reversion per sample (larger: less correlated)
eps_end: 0.1            # factor on the noise at the run's end (it starts at 1)
