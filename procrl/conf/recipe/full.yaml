# The default recipe: the paper's 150 recurrent units for actor and critic, DDPG's actor
# learning rate 3e-4, 40 000 frames (200 episodes; experiment=paper: its own 300). The
# column (experiment=woodberry), the reactor (experiment=cstr) and experiment=robust
# name it: their results were measured with it.
hidden_size: 150
lr_actor: 3.0e-4
total_frames: 40000
