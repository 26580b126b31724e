# Eq. 15 of the paper: G(z) = 0.05 z^-3 / (1 - 0.86 z^-1) = 0.05 / (z^3 - 0.86 z^2).
# Steady-state gain 0.357: set-point 5 needs u = 14.
defaults:
  - schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.plant.spec.PlantSpec
num: [0.05]             # descending powers of z (or of s when dt is null)
den: [1, -0.86, 0, 0]
dt: 1.0                 # sampling period; null for a continuous plant in s
delay: 0                # extra input delay [samples]
u_min: -10.0            # actuator limits [input unit]
u_max: 30.0             # (u_min < u_max)
allow_unstable: false  # poles outside the unit circle only with true (state then bounded)
randomize:              # a family around this plant, drawn per copy at each training reset
  gain: null            # [low, high] factor on the static gain, e.g. [0.75, 1.25]
  time_constant: null   # [low, high] factor on the pole time constants, e.g. [0.7, 1.3]
  delay: null           # [low, high] samples of dead time added, e.g. [-1, 1]
