# @package _global_
defaults:
  - override /structure: none
# The paper's method as published: the actor's output is the input itself
# (u = tanh(affine(h)), not procrl's offset-free velocity form), trained on the nominal
# plant for the paper's budget of 300 episodes × 200 steps. The rest of the defaults is
# the paper's setup (plant eq. 15, integer set-points 0…5, LSTM of 150 units,
# d_y = d_a = 2, alpha = [0.01, 0.005]).
network:
  actor: absolute
warm_start: null
plant:
  randomize:
    gain: null
    time_constant: null
    delay: null
env:
  random_output_step: 0.0
  random_input_step: 0.0
train:
  total_frames: 60000
