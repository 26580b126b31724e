# TD3: twin critics, target policy smoothing, delayed actor updates. Everything not set
# here is DDPG's (algo/ddpg.yaml).
defaults:
  - ddpg
  - _self_

lr_actor: 1.0e-4             # Adam learning rate of the actor
policy_average: 0.0          # no EMA: the actor itself is evaluated and shipped
loss:
  _target_: procrl.rl.losses.make_td3_loss  # the loss builder (procrl.rl.losses)
  policy_noise: 0.05     # std of the target policy's smoothing noise [fraction of u range]
  noise_clip: 0.125      # that noise clipped to ±noise_clip [fraction of u range]
  policy_delay: 2        # actor and targets updated every policy_delay critic updates
