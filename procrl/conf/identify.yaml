# procrl identification: python -m procrl.identify data=<csv> u_min=<low> u_max=<high>
# Fits a lag with dead time to a record of the plant's input and output by output error,
# and writes into out/: plant/identified.yaml (the plant config procrl.train takes, with
# its operating point and units, and plant.randomize from the fit's confidence region),
# plant_setpoints/identified.yaml (the set-points to train for, in the record's units),
# plant_structure/identified_internal_model{,_full}.yaml (the trim and mismatch filter),
# identification.json and fit.png; then prints the procrl.train command that trains on
# it (plant=<out>/plant/identified.yaml, from any folder).
defaults:
  - hydra_settings  # hydra writes nothing: identify writes only into out/
  - _self_

data: ???              # the CSV of the record, with a header row; or the samples.csv of a
                       # procrl.serve run (its header tells): the loop's own log, in closed loop
init: null             # the deployed controller's training run, to fine-tune on the new model
                       # (its limits, set-points and operating point kept); null: the one the
                       # serve run's folder names (.hydra/config.yaml's run=), or none
time: time             # its time column (numbers or ISO 8601 date-times); null: none, give dt
u: u                   # its input column, by the header's text: 'u="FIC101.OP (%)"' [u unit]
y: y                   # its output column, likewise: 'y="Temp [°C]"' [y unit]
dt: null               # the sampling period where there is no time column [time unit]
encoding: null         # the file's text encoding; null: UTF-8 (a BOM or none), else cp1252
sep: null              # the separator (, ; or tab); null: the one that splits the header most
decimal: null          # the decimal mark (. or ,); null: a comma where ; or tab separates 1,5
jitter: 0.25           # a time step within ±jitter of the median period is one period
gap: 1.5               # a time step over gap periods is a gap: the record splits there
min_segment: 10        # a piece between gaps shorter than this is dropped [samples]
u_min: ???             # the actuator's limits [u unit]: known, not identified (with a
u_max: ???             # deployed controller: its own)
model: auto            # auto: fopdt or sopdt, the better held-out fit; fopdt: K e^(-θs)/(τs+1); sopdt: two lags
validation_fraction: 0.3  # share of the record's end held out from the fit, judged on it
max_dead_time: null    # longest dead time tried [samples]; null: a fifth of the record, <= 100
drift: auto            # a linear trend in y fitted with the model (a disturbance, not in the
                       # plant file): true, false, or auto: kept where over 3 standard errors
                       # and Akaike's criterion improves; a record without one: the plain fit
uncertainty:           # the training family: half-widths max(widen · confidence · σ, floor)
  confidence: 2.0      # standard errors either side of the estimate (about 95 %)
  widen: 2.0           # factor on that region (σ holds the noise, not the model's structure)
  gain: 0.05           # least half-width of the gain factor (relative)
  time_constant: 0.1   # least half-width of the time-constant factor (relative)
  dead_time: 0.0       # least half-width of the dead time [samples]; whole samples
                       # (at most ±1) join the family only where it reaches them
mismatch_filter: 1.0   # structure.mismatch_filter of plant_structure/ [samples]: the shipped
                       # controller's low-pass on y - ŷ against the sensor's noise (its
                       # training runs unfiltered: structure.training_mismatch_filter=0)
trim_band: null        # structure.trim_band of plant_structure/ [y unit]; null: 0.004 of the
                       # set-points' span (the paper plant's 0.02 on 0 … 5)
setpoint:              # the set-points to train for, in the record's units of y
  low: null            # null: the PV's range in the record, widened by 10 % of its span
  high: null           # on each side (within what the actuator's limits hold)
out: outputs/identify/${now:%Y-%m-%d}/${now:%H-%M-%S}  # where the files go
