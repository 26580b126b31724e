# The feed-forward design the paper replaces: an MLP on the flattened window.
_target_: procrl.rl.networks.NetworkSpec
kind: mlp
cell: lstm      # unused by kind=mlp
hidden_size: 256
num_layers: 2
activation: relu
actor: absolute    # absolute: the paper's u = tanh(...); velocity: a PI-form output
