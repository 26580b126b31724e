# The paper's networks: one LSTM layer of 150 units for actor and critic, ReLU in the
# critic head; the actor's output the input itself, as the paper's (procrl.rl.networks).
defaults:
  - recurrent_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.rl.networks.NetworkSpec
kind: recurrent
cell: lstm
hidden_size: 150
num_layers: 1
activation: relu
actor: absolute    # absolute: the paper's u = tanh(...); velocity: a PI-form output
