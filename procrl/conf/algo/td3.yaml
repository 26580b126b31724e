# TD3: twin critics, target policy smoothing, delayed actor updates. Everything not set
# here is DDPG's (algo/ddpg.yaml).
defaults:
  - ddpg
  - _self_

lr_actor: 1.0e-4
policy_average: 0.0
policy_average_warmup: false
loss:
  _target_: procrl.rl.losses.make_td3_loss
  policy_noise: 0.05     # fraction of the actuator range
  noise_clip: 0.125      # fraction of the actuator range
  policy_delay: 2
