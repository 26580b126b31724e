# First order plus dead time, continuous: G(s) = 0.5 e^{-3 s} / (10 s + 1), sampled by
# zero-order hold every 1 time unit, the dead time as 3 samples of delay.
defaults:
  - schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.plant.spec.PlantSpec
num: [0.5]              # descending powers of s (dt is null)
den: [10.0, 1.0]
dt: null                # continuous: sampled by zero-order hold every sample_time
sample_time: 1.0        # sampling period of the continuous plant [time unit of s]
delay: 3                # the dead time, as input delay [samples]
u_min: -10.0            # actuator limits [input unit] (u_min < u_max)
u_max: 30.0
allow_unstable: false  # poles outside the unit circle only with true (state then bounded)
randomize:              # a family around this plant, drawn per copy at each training reset
  gain: null            # [low, high] factor on the static gain, e.g. [0.75, 1.25]
  time_constant: null   # [low, high] factor on the pole time constants, e.g. [0.7, 1.3]
  delay: null           # [low, high] samples of dead time added, e.g. [-1, 1]
