# The long recipe: the paper's 150 recurrent units for actor and critic, DDPG's actor
# learning rate 3e-4, 40 000 frames (200 episodes). The column (experiment=woodberry),
# the reactor (experiment=cstr), experiment=robust and experiment=paper (with its own
# 300 episodes) are trained and measured with it.
hidden_size: 150
lr_actor: 3.0e-4
total_frames: 40000
