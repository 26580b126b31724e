# @package _global_
# Claim (b): a feed-forward actor and critic on the same window instead of the LSTM.
defaults:
  - override /network: mlp
state:
  d_y: 2
  d_a: 2
reward:
  alpha: [0.01, 0.005]
