# Eqs. 10-14: r_t = -(|sp_t - y_{t+1}| + sqrt(Δu_tᵀ Q Δu_t)), Q = diag(alpha),
# alpha_1 weighs u_t - u_{t-1}. Independent of state.d_a.
defaults:
  - schema  # the typed keys (procrl.schemas)
  - _self_

alpha: [0.01, 0.005]  # alpha_k >= 0 weighs (u_{t-k+1} - u_{t-k})²; [] = none
