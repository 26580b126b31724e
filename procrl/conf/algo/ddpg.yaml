# DDPG: TorchRL's DDPGLoss, TD(0) targets, soft target updates.
defaults:
  - schema  # the typed keys (procrl.schemas)
  - _self_

# lr_actor: Adam learning rate of the actor, with its average below: the recipe's
lr_critic: 1.0e-3            # Adam learning rate of the critic
grad_clip: 10.0              # max gradient norm per network
frames_per_batch: 200        # collected per iteration, all plant copies together
init_random_frames: 2000     # uniform random inputs before the policy takes over
updates_per_frame: 0.5       # gradient updates per collected frame
batch_size: 64               # transitions per update
buffer_size: 100000          # replay capacity [transitions]
reward_scale: null           # rewards are stored multiplied by this (Q in smaller units);
                             # null: 0.5 / the set-points' span (the paper's 0.1 on 0 … 5)
policy_average: 0.999        # EMA decay of the evaluated and shipped actor, min(policy_average,
                             # (1 + n) / (10 + n)) after n updates (0: the actor itself)
loss:
  _target_: procrl.rl.losses.make_ddpg_loss  # the loss builder (procrl.rl.losses)
  _partial_: true
  gamma: 0.95                # discount per sample, in (0, 1)
  tau: 0.005                 # Polyak rate of the target networks per update, in (0, 1]
