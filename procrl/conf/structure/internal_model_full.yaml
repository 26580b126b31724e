# structure=internal_model with every setting of the structure: the default's trim and
# filter, and the settings that measured no gain on the paper plant or serve one kind of
# plant (docs/experiments.md). experiment=cstr, experiment=robust and the structure file
# procrl.identify writes beside its plant name the same schema, so these keys are there
# to override without choosing this option.
defaults:
  - internal_model            # the default's kind, trim and mismatch filter
  - internal_model_full_schema  # the typed keys (procrl.schemas)
  - _self_

training_mismatch_filter: null  # τ of the training env alone; null: mismatch_filter (the
                                # shipped controller's and its evaluations')
training_trim_band: null  # b of the training env alone; null: trim_band
model: linearised  # an ODE plant's model: linearised at the start, or nonlinear (its rhs)
model_aux: false   # nonlinear: the window's y_aux (the CSTR's T) from the model, not measured
mismatch_channel: false  # true: the window also holds y - ŷ, (ŷ, ê, y - ŷ) a sample (one loop)
trim_rest_gain: 0.0  # k_r: while y rests (moved <= b) at a held set-point, z += k_r (sp - y)
