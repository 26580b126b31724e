# A second-order discrete plant: G(z) = 0.1 / (z^2 - 1.2 z + 0.35), poles 0.5 and 0.7,
# steady-state gain 0.667.
defaults:
  - schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.plant.spec.PlantSpec
num: [0.1]              # descending powers of z (or of s when dt is null)
den: [1, -1.2, 0.35]
dt: 1.0                 # sampling period; null for a continuous plant in s
delay: 0                # extra input delay [samples]
u_min: -10.0            # actuator limits [input unit] (u_min < u_max)
u_max: 30.0
allow_unstable: false  # poles outside the unit circle only with true (state then bounded)
randomize:              # a family around this plant, drawn per copy at each training reset
  gain: null            # [low, high] factor on the static gain, e.g. [0.75, 1.25]
  time_constant: null   # [low, high] factor on the pole time constants, e.g. [0.7, 1.3]
  delay: null           # [low, high] samples of dead time added, e.g. [-1, 1]
