# procrl-serve: procrl-serve run=<run dir or .onnx> endpoint=… nodes.y=… …
# Runs the exported controller (python -m procrl.export) against a plant over OPC UA.
defaults:
  - security: sign_encrypt     # security=sign, or security=none on a test bench
  - hydra_settings
  - _self_

run: ???                       # a run directory holding controller.onnx, or a .onnx file;
                               #   re-read on SIGHUP: a new controller taken over bumplessly
watch: false                   # true: also re-read it when the file changes (no SIGHUP needed)
endpoint: opc.tcp://localhost:4840/procrl/
nodes:                         # OPC UA node ids; a list per key for several outputs/inputs,
                               #   in the order of the plant's names (e.g. [xD, xB])
  y: ns=2;s=y                  # the tracked output(s)
  setpoint: ns=2;s=setpoint    # the set-point(s)
  u: ns=2;s=u                  # the input(s) the loop writes
  y_aux: []                    # measured outputs without a set-point (the reactor's T)
period: 1.0                    # seconds between samples: the sample time it was trained at
steps: null                    # samples to run; null: until SIGINT or SIGTERM
start: bumpless                # bumpless: take over at the input the plant has; rest: as a
                               #   training episode starts (past inputs 0)
fallback: hold                 # on a fault: hold the last input, or pi: the tuned PI
safe_u: null                   # input(s) written when the loop ends (a list for several);
                               #   null: leave the last one
y_range: null                  # [low, high] of plausible outputs; outside it is a fault.
                               #   null: the trained set-point range widened by its width
setpoint_range: null           # null: the range it was trained for (from the file)
read_timeout: null             # seconds a read or write may take; null: half the period
reconnect_max_delay: 10.0      # longest wait between reconnection attempts [s]
report_every: null             # seconds between progress lines on the console; null: 60,
                               #   or a tenth of the run when steps is given and shorter

# the loop's folder: samples.csv, serve.log and hydra's record of the command (.hydra/)
hydra:
  run:
    dir: outputs/serve/${now:%Y-%m-%d}/${now:%H-%M-%S}
  output_subdir: .hydra
