# @package _global_
# The paper's budget: 300 episodes × 200 steps. Everything else in the defaults is the
# paper's setup (plant eq. 15, integer set-points 0…5, LSTM of 150 units, d_y = d_a = 2,
# alpha = [0.01, 0.005]).
train:
  total_frames: 60000
