# The paper's networks with a GRU cell instead of the LSTM (procrl.rl.networks); their
# width is the recipe's.
defaults:
  - gru_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.rl.networks.NetworkSpec
cell: gru          # the recurrent cell (network=lstm: the LSTM)
# hidden_size: units of the GRU, actor and critic each (> 0): the recipe's
num_layers: 1      # stacked GRU layers (> 0)
actor: absolute    # absolute: the paper's u = tanh(...); velocity: a PI-form output
critic_sees_plant: false  # true: the critic also reads each copy's drawn plant and loads (training only)
