# The feed-forward design the paper replaces: an MLP on the flattened window.
defaults:
  - mlp_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.rl.networks.NetworkSpec
kind: mlp
hidden_size: 256
num_layers: 2
activation: relu
actor: absolute    # absolute: the paper's u = tanh(...); velocity: a PI-form output
