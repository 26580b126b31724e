# @package _global_
# Claim (a): the input-increment penalty gives smoother control (lower TV) at little
# cost in tracking (IAE). 2 arms × 5 seeds:
#   python -m procrl.train -m experiment=claim_penalty [hydra/launcher=joblib]
#   python -m procrl.report outputs/multirun/<date>/<time>
defaults:
  - claims_budget   # 64 wide, 30 000 frames, the table's algorithm
  - _self_
hydra:
  sweeper:
    params:
      variant: baseline,no_penalty
      seed: range(5)
