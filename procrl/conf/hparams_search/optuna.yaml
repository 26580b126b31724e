# @package _global_
# Optuna search on the best validation return that procrl.train's main returns:
#   python -m procrl.train hparams_search=optuna hydra.sweeper.n_trials=30
defaults:
  - override /hydra/sweeper: optuna

hydra:
  mode: MULTIRUN
  sweeper:
    direction: maximize
    study_name: procrl
    storage: null            # e.g. sqlite:///optuna.db to share a study between workers
    n_trials: 20
    n_jobs: 1
    sampler:
      seed: 0
    params:
      algo.lr_actor: tag(log, interval(1e-5, 1e-3))
      algo.lr_critic: tag(log, interval(1e-4, 1e-2))
      algo.batch_size: choice(32, 64, 128)
      algo.updates_per_frame: choice(0.25, 0.5, 1.0)
      exploration.sigma_init: interval(0.02, 0.2)
      network.hidden_size: choice(32, 64, 150)
