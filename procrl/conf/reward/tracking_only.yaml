# Q = 0: the reward is the tracking error alone.
defaults:
  - schema  # the typed keys (procrl.schemas)
  - _self_

alpha: []  # no input-move weights: r_t = -|sp_t - y_{t+1}|
