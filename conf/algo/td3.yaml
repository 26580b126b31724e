# TD3: twin critics, target policy smoothing, delayed actor updates.
name: td3
lr_actor: 1.0e-4
lr_critic: 1.0e-3
final_lr_fraction: 1.0      # learning rates follow a half cosine to this fraction (1: constant)
grad_clip: 10.0
frames_per_batch: 200
init_random_frames: 2000
updates_per_frame: 0.5
batch_size: 64
buffer_size: 100000
priority_alpha: 0.0          # prioritized replay exponent (0: uniform)
priority_beta: 0.4           # its importance-weight exponent
n_steps: 1                   # n-step returns (1: TD(0))
reward_scale: 0.1            # rewards are stored multiplied by this (Q in smaller units)
policy_average: 0.0          # EMA decay of the evaluated and shipped actor (0: the actor itself)
loss:
  _target_: procrl.losses.make_td3_loss
  _partial_: true
  gamma: 0.95
  tau: 0.005
  policy_noise: 0.05     # fraction of the actuator range
  noise_clip: 0.125      # fraction of the actuator range
  policy_delay: 2
  loss_function: l2
