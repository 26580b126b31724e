# First order plus dead time, continuous: G(s) = 0.5 e^{-3 s} / (10 s + 1), sampled by
# zero-order hold every 1 time unit, the dead time as 3 samples of delay.
_target_: procrl.plant.PlantSpec
num: [0.5]
den: [10.0, 1.0]
dt: null
sample_time: 1.0
delay: 3
u_min: -10.0
u_max: 30.0
allow_unstable: false  # poles outside the unit circle only with true (state then bounded)
