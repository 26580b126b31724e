# The paper's networks: one LSTM layer for actor and critic, ReLU in the critic head; the
# actor's output the input itself, as the paper's (procrl.rl.networks). Their width is
# the recipe's (recipe=full: the paper's 150 units; recipe=quick: 64).
defaults:
  - recurrent_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.rl.networks.NetworkSpec
# hidden_size: units of the LSTM, actor and critic each (> 0): the recipe's
num_layers: 1      # stacked LSTM layers (> 0)
actor: absolute    # absolute: the paper's u = tanh(...); velocity: a PI-form output
critic_sees_plant: false  # true: the critic also reads each copy's drawn plant and loads (training only)
