# @package _global_
# Claim (b): an LSTM over the window beats an MLP on the same window and a memoryless
# state. 3 arms × 5 seeds:
#   python -m procrl.train -m experiment=claim_network [hydra/launcher=joblib]
defaults:
  - claims_budget   # 64 wide, 30 000 frames, the table's algorithm
  - _self_
hydra:
  sweeper:
    params:
      variant: baseline,mlp,memoryless
      seed: range(5)
