_target_: procrl.networks.NetworkSpec
kind: recurrent
cell: gru
hidden_size: 150
num_layers: 1
activation: relu
critic_layers: 1          # feed-forward layers after the critic's RNN (the paper: 1)
