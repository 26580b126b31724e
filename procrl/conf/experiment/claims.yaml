# @package _global_
# All three claims in one sweep, each arm run once: 5 arms × 5 seeds. README's
# "Reproducing the paper" table is procrl.report on this sweep:
#   python -m procrl.train -m experiment=claims hydra/launcher=joblib
#   python -m procrl.report outputs/multirun/<date>/<time>
# (a) baseline vs no_penalty; (b) baseline vs mlp vs memoryless;
# (c) memoryless (d = 0) vs baseline (d = 2) vs window5 (d = 5).
defaults:
  - claims_budget   # 64 wide, 30 000 frames, the table's algorithm
  - _self_
hydra:
  sweeper:
    params:
      variant: baseline,no_penalty,mlp,memoryless,window5
      seed: range(5)
