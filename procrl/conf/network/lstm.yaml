# The paper: one LSTM layer of 150 units for actor and critic, ReLU in the critic head.
_target_: procrl.networks.NetworkSpec
kind: recurrent
cell: lstm
hidden_size: 150
num_layers: 1
activation: relu
