# @package _global_
defaults:
  - override /recipe: full  # the recipe its results were measured with
  - override /structure: none
# The paper's method as published: the actor alone (structure=none), its output the input
# itself (u = tanh(affine(h)), the default network.actor=absolute), trained on the
# nominal plant for the paper's budget of 300 episodes × 200 steps. The rest of the
# defaults is the paper's setup (plant eq. 15, integer set-points 0…5, LSTM of 150 units,
# d_y = d_a = 2, alpha = [0.01, 0.005]).
train:
  total_frames: 60000  # 300 episodes × 200 steps
