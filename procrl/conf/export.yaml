# procrl export: python -m procrl.export run=<run dir> [out=<file>] [controller=controller.pt]
# Writes the run's controller as ONNX, checked against torch on random inputs, to be run
# without torch by procrl.runtime.OnnxController.load(<file or run dir>).
defaults:
  - hydra_settings  # hydra writes nothing: export writes only the .onnx file
  - _self_

run: ???                       # a run directory of procrl.train
out: null                      # the .onnx file to write; null: <run>/controller.onnx
controller: controller.pt      # the run's controller file (or controller_final.pt)
