"""The exothermic continuous stirred-tank reactor (CSTR) as a right-hand side
``dx/dt = f(x, u)``, batched: the example of a nonlinear plant (``plant=cstr``) that a
user copies for a process of their own.

One definition serves torch tensors (the env and the internal model in training) and
numpy arrays (the nonlinear internal model of a controller run by the torch-free
``procrl_runtime``): it uses only arithmetic, slicing and the ``exp``/``concatenate`` of
the array's own library, and it imports numpy alone.

State ``x = (Ca [mol/L], T [K])``, input ``u = (Tc [K])``, the coolant temperature.
Parameters as pc-gym and APMonitor give them (time in minutes).
"""

from __future__ import annotations

import sys

import numpy as np


def array_library(x):
    """numpy for an ndarray, else torch (already imported, since ``x`` is a tensor)."""
    return np if isinstance(x, np.ndarray) else sys.modules["torch"]


def cstr(
    x,
    u,
    *,
    q: float = 100.0,
    volume: float = 100.0,
    rho: float = 1000.0,
    heat_capacity: float = 0.239,
    reaction_heat: float = -5.0e4,
    activation_temperature: float = 8750.0,
    k0: float = 7.2e10,
    ua: float = 5.0e4,
    feed_temperature: float = 350.0,
    feed_concentration: float = 1.0,
):
    """``d(Ca, T)/dt`` ``[*B, 2]`` of states ``x`` ``[*B, 2]`` under coolant ``u`` ``[*B, 1]``.

    ``dCa/dt = q/V (Caf - Ca) - k0 exp(-EA_R / T) Ca``,
    ``dT/dt = q/V (Ti - T) + (-ΔH)/(ρ C) k0 exp(-EA_R / T) Ca + UA/(ρ C V) (Tc - T)``,
    with ``q`` [L/min], ``volume`` V [L], ``rho`` ρ [g/L], ``heat_capacity`` C [J/(g K)],
    ``reaction_heat`` ΔH [J/mol], ``activation_temperature`` EA_R [K], ``k0`` [1/min],
    ``ua`` UA [J/(min K)], ``feed_temperature`` Ti [K], ``feed_concentration`` Caf [mol/L].
    """
    xp = array_library(x)
    ca, temperature = x[..., 0:1], x[..., 1:2]
    rate = k0 * xp.exp(-activation_temperature / temperature) * ca
    flow = q / volume
    d_ca = flow * (feed_concentration - ca) - rate
    d_t = (
        flow * (feed_temperature - temperature)
        + (-reaction_heat) / (rho * heat_capacity) * rate
        + ua / (rho * heat_capacity * volume) * (u[..., 0:1] - temperature)
    )
    return xp.concatenate([d_ca, d_t], axis=-1)
