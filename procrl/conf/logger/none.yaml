# No TensorBoard events (metrics.json and the controller are still written).
defaults:
  - schema  # the typed keys (procrl.schemas)
  - _self_

tensorboard: false  # no <run_dir>/tensorboard events
