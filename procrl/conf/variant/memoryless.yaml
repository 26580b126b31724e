# @package _global_
# Claims (b) and (c): the memoryless state d_y = d_a = 0, (y_t, sp_t - y_t) only.
state:
  d_y: 0
  d_a: 0
reward:
  alpha: [0.01, 0.005]
