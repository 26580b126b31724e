# @package _global_
# Claim (a): the input-increment penalty gives smoother control (lower TV) at little
# cost in tracking (IAE). 2 arms × 5 seeds:
#   python -m procrl.train -m experiment=claim_penalty [hydra/launcher=joblib]
#   python -m procrl.report outputs/multirun/<date>/<time>
# The claims budget: every arm, LSTM or MLP, 64 units wide, 30 000 frames (150
# episodes): 25 runs fit in about 40 minutes on two cores with hydra/launcher=joblib.
network:
  hidden_size: 64
train:
  total_frames: 30000
hydra:
  sweeper:
    params:
      variant: baseline,no_penalty
      seed: range(5)
