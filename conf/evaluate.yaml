# procrl evaluation: python -m procrl.evaluate run=<run dir> [overrides]
# The plant defaults to the one the run was trained on; override any plant.* field (or
# plant=<option>) to evaluate on another plant: the PI keeps the gains tuned on the
# training plant, the optimum always knows the plant it controls. Noise and disturbance
# are off by default (the public protocol).
defaults:
  - plant: paper
  - override hydra/job_logging: disabled
  - override hydra/hydra_logging: disabled
  - _self_

run: ???                       # a run directory of procrl.train
controller: controller.pt      # or controller_final.pt
protocol:
  name: test
  setpoints: [1.0, 2.0, 3.0, 4.0, 5.0, 0.5, 2.5, 4.5]   # numbers, or one list per episode
  hold: 50                     # samples per value when setpoints are lists (a schedule)
  steps: 200
  alpha: [0.01, 0.005]         # fixed evaluation cost, whatever the training reward
  noise_std: 0.0               # Gaussian noise on the measured y
  disturbance_size: 0.0        # step output disturbance [y unit]
  disturbance_time: 100
state:                         # null: the controller's own window (it must match)
  d_y: null
  d_a: null
baselines:
  pi: true
  optimum: true
  optimum_horizon: 30
figure_episodes: [0, 2, 4, 6]
seed: 0

# Results go to <run>/evaluation/<protocol.name>-<time>/ (written by procrl.evaluate once
# the run is validated); hydra itself writes nothing.
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
