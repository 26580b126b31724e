# TensorBoard event files under <run_dir>/tensorboard.
defaults:
  - schema  # the typed keys (procrl.schemas)
  - _self_

tensorboard: true  # scalars and tracking figures under <run_dir>/tensorboard
