# TensorBoard event files under <run_dir>/tensorboard.
tensorboard: true
