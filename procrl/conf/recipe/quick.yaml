# @package _global_
# The quick recipe: the paper's LSTM (or GRU) actor and critic at 64 units each, DDPG's
# actor learning rate 1e-3, 30 000 frames (150 episodes; the exploration noise anneals
# over them). A first look in about half the time of recipe=full, with a wider spread
# over seeds: 2.7-6.9 % short of the optimum on seeds 0-2 (recipe=full: 2.9-3.8 %).
# network=mlp and algo=td3 keep their own width and rate. What it costs and ships:
# docs/performance.md, *Time to quality*; each setting measured on its way:
# docs/experiments.md, *Time to a good controller*.
network:
  hidden_size: 64
algo:
  lr_actor: 1.0e-3
train:
  total_frames: 30000
