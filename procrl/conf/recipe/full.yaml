# @package _global_
# The default recipe: the paper's 150 recurrent units for actor and critic, DDPG's actor
# learning rate 3e-4, 40 000 frames (200 episodes; experiment=paper: its own 300). The
# column (experiment=woodberry), the reactor (experiment=cstr) and experiment=robust
# name it: their results were measured with it. It comes before the groups' options in
# the defaults list: network=mlp and algo=td3 keep their own width and rate.
network:
  hidden_size: 150
algo:
  lr_actor: 3.0e-4
train:
  total_frames: 40000
