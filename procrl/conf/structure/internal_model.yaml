# The internal-model structure around the actor (procrl.plant.structure): the plant's nominal
# model runs beside it on the applied input; the actor sees (ŷ, sp - y + z), where the
# trim z integrates the error clipped to ±trim_band. Offset-free at every rest point
# inside the input bounds, for any actor and any stable plant. The structure's other
# settings (an ODE plant's nonlinear model, the training env's own filter and band, the
# mismatch channel, the resting trim): structure=internal_model_full.
defaults:
  - internal_model_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.plant.structure.StructureSpec
kind: internal_model  # the model and trim around the actor; none: structure=none
trim_gain: 0.05   # k_z: trim per sample per unit of clipped error
trim_band: 0.02   # b: the error is clipped to [-b, b] before it is integrated [units of y_scale]
predict: false    # true: the window holds ŷ(t+h|t), the model's output over its dead time h,
                  # and the error against it (the Smith predictor's), instead of ŷ_t
mismatch_filter: 0.0  # τ: low-pass on the plant-model mismatch y - ŷ [samples]; 0 = none
