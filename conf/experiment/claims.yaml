# @package _global_
# All three claims in one sweep, each arm run once: 5 arms × 5 seeds. README's
# "Reproducing the paper" table is procrl.report on this sweep:
#   python -m procrl.train -m experiment=claims hydra/launcher=joblib
#   python -m procrl.report outputs/multirun/<date>/<time>
# (a) baseline vs no_penalty; (b) baseline vs mlp vs memoryless;
# (c) memoryless (d = 0) vs baseline (d = 2) vs window5 (d = 5).
# The claims budget: every arm, LSTM or MLP, 64 units wide, 30 000 frames (150
# episodes): 25 runs fit in about 40 minutes on two cores with hydra/launcher=joblib.
network:
  hidden_size: 64
train:
  total_frames: 30000
# The learning rate and (no) actor average the README claims table was measured with,
# before algo.lr_actor = 2e-4 and algo.policy_average = 0.999 became the defaults.
algo:
  lr_actor: 1.0e-4
  policy_average: 0.0
hydra:
  sweeper:
    params:
      variant: baseline,no_penalty,mlp,memoryless,window5
      seed: range(5)
