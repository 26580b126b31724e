# @package _global_
# The paper's exact setup: plant eq. 15, integer set-points 0…5, 300 episodes × 200 steps,
# LSTM of 150 units, d_y = d_a = 2, alpha = [0.01, 0.005].
defaults:
  - override /plant: paper
  - override /setpoint: paper
  - override /reward: paper
  - override /network: lstm
  - override /algo: ddpg
state:
  d_y: 2
  d_a: 2
env:
  max_steps: 200
train:
  total_frames: 60000
network:
  hidden_size: 150
