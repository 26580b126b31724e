# The Wood–Berry distillation column (Wood & Berry 1973), time in minutes.
# Inputs u = (reflux R, steam S), deviations [lb/min]; outputs y = (xD, xB), the
# distillate and bottoms compositions, deviations [mol %]:
#   G11 = 12.8 e^{-s} / (16.7 s + 1)    G12 = -18.9 e^{-3 s} / (21.0 s + 1)
#   G21 =  6.6 e^{-7 s} / (10.9 s + 1)  G22 = -19.4 e^{-3 s} / (14.4 s + 1)
# Sampled every minute by zero-order hold, each dead time as whole samples.
defaults:
  - mimo_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.plant.mimo.TransferMatrix
num:                     # [output][input]: coefficients in descending powers of s
  - [[12.8], [-18.9]]
  - [[6.6], [-19.4]]
den:
  - [[16.7, 1.0], [21.0, 1.0]]
  - [[10.9, 1.0], [14.4, 1.0]]
delay:                   # dead time of each channel [samples] (= minutes at sample_time 1)
  - [1, 3]
  - [7, 3]
dt: null                 # continuous channels in s, sampled every sample_time
sample_time: 1.0         # [min]
u_min: [-1.0, -1.0]      # actuator limits per input [lb/min]
u_max: [1.0, 1.0]
y_scale: [1.0, 1.0]      # reward: one unit of tracking error per output [mol %]
u_scale: [1.0, 1.0]      # reward: one unit of input move per input [lb/min]
y_names: [xD, xB]        # labels in figures, reports and node lists
u_names: [R, S]
