# @package _global_
# The claims budget, shared by the claim_* and claims experiments (their defaults list):
# every arm, LSTM or MLP, 64 units wide, 30 000 frames (150 episodes), so that 25 runs
# fit in about 25 minutes on two cores with hydra/launcher=joblib; the actor learns at
# 1e-4 and is shipped without the weight average. The claims are the paper's, so the
# actor is the paper's alone (structure=none, the default network.actor=absolute) on the
# nominal plant.
defaults:
  - override /structure: none
network:
  hidden_size: 64
train:
  total_frames: 30000
algo:
  lr_actor: 1.0e-4
  policy_average: 0.0
