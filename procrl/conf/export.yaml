# procrl export: python -m procrl.export run=<run dir> [out=<file>] [controller=controller.pt]
# Writes the run's controller as ONNX, checked against torch on random inputs, to be run
# without torch by procrl.runtime.OnnxController.load(<file or run dir>).
defaults:
  - override hydra/job_logging: procrl  # warnings on the console; keeps procrl's loggers on
  - override hydra/hydra_logging: disabled
  - _self_

run: ???                       # a run directory of procrl.train
out: null                      # the .onnx file to write; null: <run>/controller.onnx
controller: controller.pt      # the run's controller file (or controller_final.pt)

# export writes only the .onnx file: hydra itself writes nothing
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
