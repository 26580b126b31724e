# @package _global_
# The default recipe: the paper's LSTM actor and critic at 64 units each, the actor's
# learning rate 1e-3, 30 000 frames (150 episodes; the exploration noise anneals over
# them). What it costs and ships, beside recipe=full: docs/performance.md, *Time to
# quality*; each lever measured on its way: docs/experiments.md, *Time to a good
# controller*.
network:
  hidden_size: 64
algo:
  lr_actor: 1.0e-3
train:
  total_frames: 30000
