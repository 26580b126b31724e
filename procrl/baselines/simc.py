"""Skogestad's SIMC PI, the rule an engineer tunes by from a first-order-plus-dead-time
model: the FOPDT fitted to a plant's step response, then the rule's gains.

Torch-free (numpy, scipy, python-control), so ``procrl.identify`` reports the SIMC PI
of the model it identifies without importing the RL stack.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

from procrl.plant.spec import PlantSpec
from procrl_runtime import PIController

SIMC = "PI (SIMC)"  # its label in every comparison's tables and figures


def _step_response(plant: PlantSpec, samples: int) -> np.ndarray:
    """``y_0 … y_{samples-1}`` for ``u_t = 1`` from rest [y unit per u unit]."""
    a, b, c, d = plant.state_space()
    x, response = np.zeros(a.shape[0]), np.zeros(samples)
    for k in range(1, samples):
        x = a @ x + b[:, 0]
        response[k] = c[0] @ x + d[0, 0]
    return response


def fit_fopdt(plant: PlantSpec, samples: int = 500) -> tuple[float, float, float]:
    """``(gain, dead_time, time_constant)`` of ``K e^{-θs} / (τ s + 1)`` fitting the step.

    Gain is the steady-state gain; ``θ`` [time unit] and ``τ`` [time unit] are a
    least-squares fit to the sampled step response, started from the 63 % rise method.
    """
    gain = plant.steady_state_gain
    if not (math.isfinite(gain) and gain != 0 and plant.is_stable):
        raise ValueError(f"FOPDT fit needs a stable plant with finite non-zero gain, got {gain}")
    dt = plant.period
    time = dt * np.arange(samples)
    response = _step_response(plant, samples) / gain
    dead_time = dt * max(int(np.argmax(np.abs(response) > 1e-3)) - 1, 0)
    rise = dt * int(np.argmax(response >= 1.0 - math.exp(-1.0)))
    start = (dead_time, max(rise - dead_time, dt))

    def residual(theta_tau: np.ndarray) -> np.ndarray:
        shifted = np.maximum(time - theta_tau[0], 0.0)
        return 1.0 - np.exp(-shifted / theta_tau[1]) - response

    fit = least_squares(residual, start, bounds=([0.0, 1e-6 * dt], [np.inf, np.inf]))
    return gain, float(fit.x[0]), float(fit.x[1])


def simc_pi(plant: PlantSpec, tau_c: float | None = None) -> PIController:
    """Skogestad's SIMC PI from an FOPDT fit, as discrete velocity-form gains.

    ``Kc = τ / (K (τc + θ))``, ``τI = min(τ, 4 (τc + θ))`` with the rule's default
    ``τc = θ``. A controller that samples every ``Δ`` and holds its output adds about
    ``Δ / 2`` of dead time, so ``θ`` is the fitted dead time plus ``Δ / 2`` (Skogestad
    2003, for digital implementation); the velocity form then has ``kp = Kc`` and
    ``ki = Kc Δ / τI``. On the paper plant: ``kp`` 3.71, ``ki`` 0.56.

    Parameters
    ----------
    plant : PlantSpec
        A stable process; reverse acting (a negative gain) gives negative gains.
    tau_c : float > 0 or None
        Desired closed-loop time constant [time unit]; default the effective dead time.
    """
    return simc_from_fopdt(*fit_fopdt(plant), plant, tau_c)


def simc_from_fopdt(
    gain: float,
    fitted_dead_time: float,
    time_constant: float,
    plant: PlantSpec,
    tau_c: float | None = None,
) -> PIController:
    """:func:`simc_pi` from an FOPDT fit already made (:func:`fit_fopdt`'s tuple); the
    gains take the sign of the process ``gain``."""
    if not (gain != 0 and math.isfinite(gain)):
        raise ValueError(f"simc_pi needs a finite, non-zero process gain, got {gain}")
    dead_time = fitted_dead_time + plant.period / 2  # the hold's half period
    if tau_c is None:
        tau_c = dead_time
    if not tau_c > 0:
        raise ValueError(f"simc_pi tau_c must be > 0 [time unit], got {tau_c}")
    kc = time_constant / (gain * (tau_c + dead_time))
    tau_i = min(time_constant, 4.0 * (tau_c + dead_time))
    return PIController(kc, kc * plant.period / tau_i, plant.u_min, plant.u_max)
