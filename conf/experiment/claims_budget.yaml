# @package _global_
# The claims budget, shared by the claim_* and claims experiments (their defaults list):
# every arm, LSTM or MLP, 64 units wide, 30 000 frames (150 episodes), so that 25 runs
# fit in about 40 minutes on two cores with hydra/launcher=joblib. The actor learning
# rate and (no) actor average are those README's claims table was measured with, before
# algo.policy_average = 0.999 and a larger algo.lr_actor became the defaults.
network:
  hidden_size: 64
train:
  total_frames: 30000
algo:
  lr_actor: 1.0e-4
  policy_average: 0.0
