# @package _global_
# Claim (b): an LSTM over the window beats an MLP on the same window and a memoryless
# state. 3 arms × 5 seeds:
#   python -m procrl.train -m experiment=claim_network [hydra/launcher=joblib]
# The claims budget: every arm, LSTM or MLP, 64 units wide, 30 000 frames (150
# episodes): 25 runs fit in about 40 minutes on two cores with hydra/launcher=joblib.
network:
  hidden_size: 64
train:
  total_frames: 30000
hydra:
  sweeper:
    params:
      variant: baseline,mlp,memoryless
      seed: range(5)
