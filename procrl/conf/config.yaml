# procrl training configuration. The defaults are the paper's setup: plant eq. 15,
# integer set-points 0…5, LSTM actor and critic of 150 units, d_y = d_a = 2,
# alpha = [0.01, 0.005]; the budget is 200 episodes × 200 steps (recipe=full;
# experiment=paper: the paper's 300; recipe=quick: 64 units, 150 episodes).
# train, env and algo are checked by procrl.config before any work starts.
defaults:
  - training_schema       # the typed keys (procrl.schemas)
  - plant: paper
  - setpoint: paper
  - optional plant_setpoints: ${plant}  # a plant file's own set-points (procrl.identify's)
  - reward: paper
  - recipe: full           # network width, actor learning rate and frames: full or quick
  - network: lstm          # (after the recipe: network=mlp and algo=td3 keep their own)
  - structure: internal_model
  - optional plant_structure: ${plant}_${structure}  # a plant file's own structure settings
  - algo: ddpg
  - exploration: gaussian
  - logger: tensorboard
  - _self_
  - variant: null          # an arm of the paper's claims (conf/experiment/claim_*.yaml)
  - experiment: null
  - hparams_search: null
  - debug: null
  - override hydra/job_logging: procrl

seed: 0  # random seed of the run: torch (networks, exploration, replay) and the env's draws
# Continue a killed run from its last checkpoint: resume=<run dir> (its own config is used).
resume: null
# Fine-tune a trained run on this config (e.g. a changed plant): init=<run dir> starts
# from that run's actor and critic (and their targets); everything else starts anew.
init: null
# With init=: the networks read and write the input scaled by this plant's static gain
# over the one they were trained for, so the fine-tune starts at the trained loop on a
# plant whose gain moved (docs/design.md, the carried gain; the paper's actor, one loop).
init_gain: true
# Start the velocity actor (network.actor=velocity) at the PI tuned on the plant's model
# (pi), or at fixed, sluggish PI gains (null). Ignored with init= and resume=.
warm_start: null
# Where the run writes everything (hydra's run/sweep dir unless overridden).
run_dir: ${hydra:runtime.output_dir}

state:  # eq. 9: (y, sp - y) at t-d_y … t, and u_{t-1} … u_{t-d_a}
  d_y: 2  # past samples of (y, sp - y) beside the current one [samples, >= 0]
  d_a: null  # past inputs u_{t-1} … u_{t-d_a} [samples, >= 0]; null: every input still in
             # flight through the plant's dead time (the paper plant's 2; 2 with structure.predict)

env:
  num_envs: 8            # plant copies stepped together by the collector
  max_steps: 200         # episode length T [samples]; truncated, not terminated
  noise_std: 0.0         # Gaussian noise on the measured y [y unit]; 0 = off
  random_output_step: 0.0  # per episode, an unmeasured output step in [-s, s] at a random sample
  random_input_step: 0.0   # the same on the applied input [u unit]; 0 = off
  random_loads: false      # per episode, a step in [-s, s] on each parameter of plant.loads (ODE)

train:
  # total_frames: frames in all, the recipe's (full 40 000, quick 30 000)
  eval_every_frames: 1000        # greedy evaluation on validation and test protocols, every
                                 # tenth (and the last) with the tracking figure in TensorBoard
  checkpoint_every_frames: 20000 # frames between checkpoints (what resume= continues from)
  progress: true                 # tqdm progress bar
  baselines: true                # at the end: best controller vs tuned PI and optimum
  validate_on: nominal           # choose the shipped controller on the nominal plant, or
                                 # family: on it and every corner of plant.randomize
  time_budget_s: null            # stop by itself after this many seconds of training (the
                                 # loop; setup and the final comparison aside); null: none
  plateau_frames: null           # stop by itself after this many frames without a better
                                 # validation return; null: run total_frames

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}  # a single run's folder
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}  # a -m sweep's folder
    subdir: ${hydra.job.num}  # one subfolder per job of the sweep
  job:
    chdir: false  # the run works in the folder it was started from, not in run_dir
