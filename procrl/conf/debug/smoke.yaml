# @package _global_
# A few hundred frames: a full train (collect, update, evaluate, checkpoint) in seconds.
# No PI tuning for a warm start (seconds of its own), whatever else asks for one; the
# command line's warm_start=pi still does.
warm_start: null
train:
  total_frames: 400
  eval_every_frames: 200
  checkpoint_every_frames: 200
  progress: false
  baselines: false
env:
  num_envs: 4
algo:
  frames_per_batch: 100
  init_random_frames: 100
  batch_size: 32
  buffer_size: 1000
network:
  hidden_size: 16
