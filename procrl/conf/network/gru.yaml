defaults:
  - recurrent_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.rl.networks.NetworkSpec
kind: recurrent
cell: gru
hidden_size: 150
num_layers: 1
activation: relu
actor: absolute    # absolute: the paper's u = tanh(...); velocity: a PI-form output
