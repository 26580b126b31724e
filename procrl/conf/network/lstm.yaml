# The paper's networks: one LSTM layer of 150 units for actor and critic, ReLU in the
# critic head; the actor's output in the offset-free velocity form (procrl.networks).
_target_: procrl.networks.NetworkSpec
kind: recurrent
cell: lstm
hidden_size: 150
num_layers: 1
activation: relu
actor: velocity    # velocity: offset-free PI-form output; absolute: the paper's u = tanh(...)
