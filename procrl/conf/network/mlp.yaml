# The feed-forward design the paper replaces: an MLP on the flattened window, ReLU in its
# layers and the critic head. Its width is its own, whatever the recipe.
defaults:
  - mlp_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.rl.networks.NetworkSpec
kind: mlp          # feed-forward on the flattened window and past inputs
hidden_size: 256   # units of each hidden layer (> 0)
num_layers: 2      # stacked hidden layers (> 0)
actor: absolute    # absolute: the paper's u = tanh(...); velocity: a PI-form output
critic_sees_plant: false  # true: the critic also reads each copy's drawn plant and loads (training only)
