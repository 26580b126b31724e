# procrl-plant-server model=<run dir or controller.onnx> endpoint=… period=…
# The plant an exported controller was trained on (the model its file records), served over
# OPC UA: ns=2;s=y, ns=2;s=setpoint, ns=2;s=u, ns=2;s=sample for one loop; for several a
# variable per signal, named by the plant: ns=2;s=<output>, ns=2;s=setpoint.<output>,
# ns=2;s=<input> (e.g. xD, setpoint.xD, R).
defaults:
  - security: sign_encrypt     # security=sign, or security=none on a test bench
  - hydra_settings             # hydra writes nothing: the server keeps no files
  - _self_

model: null                # a run directory holding controller.onnx, or a .onnx file: its plant
endpoint: opc.tcp://0.0.0.0:4840/procrl/
period: 1.0                # wall seconds per plant sample; below the plant's dt runs faster
initial_setpoint: null     # the set-point nodes' value at start (clients may write them):
                           #   a number, one per tracked output, or null: the start's output
noise_std: 0.0             # std of Gaussian noise on every measured y [y unit]
disturbance:               # a step added to every output from sample `time` on
  size: 0.0
  time: 0
input_disturbance:         # a step added to every applied input from sample `time` on
  size: 0.0
  time: 0
# Faults to inject, e.g. '[{at: 60, samples: 3, y: .nan}, {at: 90, y: 1000}, {at: 120, stall: 2}]':
# `y` is published instead of every measured output for `samples` samples; `stall` freezes the
# server (no answers) for that many seconds.
faults: []
# Set-point changes the server writes itself, e.g. '[{at: 50, value: 3}, {at: 200, value: 1}]'
# (a value for every tracked output, or a list of one per output): an operator on a bench.
setpoint_changes: []
wait_for_client: false     # true: the plant's clock starts at the first write to u
steps: null                # plant samples to serve; null: until SIGINT or SIGTERM
seed: 0                    # of the measurement noise
