# @package _global_
# The paper's controller as configured: LSTM over the (y, e) window, d_y = d_a = 2,
# input-increment penalty alpha = [0.01, 0.005]. The arm the claims are measured against.
state:
  d_y: 2
  d_a: 2
reward:
  alpha: [0.01, 0.005]
