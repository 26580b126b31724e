# @package _global_
# Claim (c): a longer window, d_y = d_a = 5.
state:
  d_y: 5
  d_a: 5
reward:
  alpha: [0.01, 0.005]
