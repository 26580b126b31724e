# procrl evaluation: python -m procrl.evaluate run=<run dir> [overrides]
# The plant is the run's own: plant.<field>=… changes that field of it, plant=<option>
# evaluates on that option instead (the plant group below only types the overrides).
# The PI keeps the gains tuned on the training plant; the optimum knows the plant it
# controls. The protocol is the public test (procrl.plant.protocol): every field is an
# override, e.g. protocol.noise_std=0.05 or 'protocol.setpoints=[[1,4,2,5],[3,0.5,4.5,2]]'.
defaults:
  - protocol: test
  - plant: paper
  - structure: null            # the trained one; internal_model or none: around the actor
  - override hydra/job_logging: disabled
  - override hydra/hydra_logging: disabled
  - _self_

run: ???                       # a run directory of procrl.train
controller: controller.pt      # or controller_final.pt
baselines:
  pi: true
  optimum: true
  optimum_horizon: 30          # receding horizon of the optimum [samples]

# Results go to <run>/evaluation/<protocol.name>-<time>/ (written by procrl.evaluate once
# the run is validated); hydra itself writes nothing for one evaluation (a -m sweep of
# evaluations writes hydra's multirun.yaml under multirun/).
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
