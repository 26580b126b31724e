# procrl evaluation: python -m procrl.evaluate run=<run dir> [overrides], or a controller from
# outside procrl: python -m procrl.evaluate controller=<spec> plant=<plant> [overrides]
# The plant is the run's own: plant.<field>=… changes that field of it, plant=<option>
# evaluates on that option instead (the plant group below only types the overrides).
# The PIs keep the gains tuned on the training plant (procrl's tuning and SIMC's rule);
# the optimum knows the plant it controls. The protocol is the public test
# (procrl.plant.protocol): every field is an override, e.g. protocol.noise_std=0.05 or
# 'protocol.setpoints=[[1,4,2,5],[3,0.5,4.5,2]]'.
defaults:
  - protocol: test
  - plant: paper
  - structure: null            # the trained one; internal_model or none: around the actor
  - hydra_settings
  - _self_

run: null                      # a run directory of procrl.train
controller: null               # with run=: its file (null: controller.pt; or controller_final.pt);
                               #   without: a controller from outside procrl, judged on plant=:
                               #   pi:kp=<kp>,ki=<ki>, <file>.onnx, <module>:<Class>, <file.py>:<Class>
baselines:
  pi: true                     # the PI tuned on the training plant (as the run recorded it)
  simc: true                   # Skogestad's SIMC PI of the training plant's FOPDT fit
  optimum: true
  optimum_horizon: 30          # receding horizon of the optimum [samples]

# Each evaluation writes into hydra's folder for it, <run>/evaluation/<protocol.name>-<time>/
# (a controller from outside procrl: outputs/evaluate/<its name>/<protocol.name>-<time>/),
# with hydra's record of the command in .hydra/ (config.yaml, overrides.yaml). A -m sweep
# writes each job's folder there too, and hydra's multirun.yaml under outputs/multirun/.
hydra:
  run:
    dir: ${procrl.evaluation_dir:${run},${controller}}/${protocol.name}-${now:%Y%m%d-%H%M%S-%f}
  sweep:
    dir: outputs/multirun/evaluate/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${procrl.absolute:${procrl.evaluation_dir:${run},${controller}}}/${protocol.name}-${now:%Y%m%d-%H%M%S-%f}
  output_subdir: .hydra
