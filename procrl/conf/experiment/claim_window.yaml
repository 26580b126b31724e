# @package _global_
# Claim (c): the window length, d_y = d_a in {0, 2, 5}. 3 arms × 5 seeds:
#   python -m procrl.train -m experiment=claim_window [hydra/launcher=joblib]
defaults:
  - claims_budget   # 64 wide, 30 000 frames, the table's algorithm
  - _self_
hydra:
  sweeper:
    params:
      variant: memoryless,baseline,window5
      seed: range(5)
