# @package _global_
# The long recipe: the paper's 150 LSTM units for actor and critic, the actor's learning
# rate 3e-4, 40 000 frames (200 episodes). The column (experiment=woodberry), the
# reactor (experiment=cstr) and experiment=robust are trained and measured with it.
network:
  hidden_size: 150
algo:
  lr_actor: 3.0e-4
train:
  total_frames: 40000
