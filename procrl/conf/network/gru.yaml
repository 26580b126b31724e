# The paper's networks with a GRU cell instead of the LSTM (procrl.rl.networks).
defaults:
  - recurrent_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.rl.networks.NetworkSpec
kind: recurrent    # recurrent (LSTM or GRU over the window) or mlp (network=mlp)
cell: gru          # lstm or gru
hidden_size: ${recipe.hidden_size}  # units of the GRU, actor and critic each (> 0): the recipe's
num_layers: 1      # stacked GRU layers (> 0)
activation: relu   # relu, tanh, elu or silu: the critic head's layers
actor: absolute    # absolute: the paper's u = tanh(...); velocity: a PI-form output
critic_sees_plant: false  # true: the critic also reads each copy's drawn plant and loads (training only)
