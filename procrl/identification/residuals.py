"""Whether a fit's residuals are white: what is left is the sensor's noise, or the model
misses dynamics, a drift or a disturbance.

The residuals' autocorrelation at lags 1 … :data:`LAGS` (over the segments: no product
reaches across a gap) against the band ``±2.58 / √N`` that holds 99 % of a white
sequence's at each lag (MATLAB's ``resid``). Twenty lags at 99 % each leave one outside
by chance in one record of five, so the verdict is the Ljung–Box statistic
``Q = N (N + 2) Σ r_k² / N_k`` (``N_k`` the products at lag ``k``) against its χ² 99 %
quantile with :data:`LAGS` degrees of freedom: white noise fails it once in 100 records.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import chdtri

LAGS = 20  # the lags tested [samples]
BAND_Z = 2.58  # the band's half-width in standard errors: 99 % of a white lag inside
RISK = 0.01  # the share of white records the verdict calls not white


def autocorrelation(residuals: np.ndarray, runs, lags: int) -> tuple[np.ndarray, np.ndarray]:
    """``(r, pairs)``: the normalised autocorrelation at lags ``0 … lags`` of the
    residuals, each run's products within it, and how many products each lag has."""
    centred = residuals - residuals.mean()
    # products summed, not BLAS's dot: on a loaded machine its threads on long vectors
    # take milliseconds a call where the sum takes microseconds
    power = float(np.sum(centred * centred)) or 1.0
    r, pairs = np.zeros(lags + 1), np.zeros(lags + 1)
    for start, stop in runs:
        part = centred[start:stop]
        for k in range(min(lags, part.size - 1) + 1):
            r[k] += float(np.sum(part[: part.size - k] * part[k:]))
            pairs[k] += part.size - k
    return r / power, pairs


def whiteness(residuals: np.ndarray, runs, lags: int = LAGS) -> dict:
    """The check of the residuals of the fitted samples ``residuals`` (``runs`` their
    segments): ``lags``, ``band``, the worst lag and its correlation, how many lags lie
    outside the band, the Ljung–Box ``q`` and its ``threshold``, and ``white``."""
    samples = residuals.size
    lags = max(min(lags, samples // 4), 1)
    r, pairs = autocorrelation(residuals, runs, lags)
    r, pairs = r[1:], pairs[1:]
    band = BAND_Z / math.sqrt(samples)
    worst = int(np.argmax(np.abs(r)))
    used = pairs > 0
    q = samples * (samples + 2) * float(np.sum(r[used] ** 2 / pairs[used]))
    threshold = float(chdtri(lags, RISK))
    return {
        "lags": int(lags),
        "band": band,
        "worst_lag": worst + 1,
        "worst": float(r[worst]),
        "outside": int(np.count_nonzero(np.abs(r) > band)),
        "ljung_box": q,
        "threshold": threshold,
        "white": bool(math.isfinite(q) and q <= threshold),
    }


def whiteness_warning(check: dict, kind: str, drift_kept: bool) -> str | None:
    """The one line that says why residuals are not white and what to try, for the
    check :func:`whiteness` made of a ``kind`` fit; None when they are white."""
    if check["white"]:
        return None
    slow = check["worst"] > 0 and check["outside"] >= check["lags"] // 2
    cause = "a slow drift" if slow and not drift_kept else "unmodelled dynamics"
    options = ["model=sopdt (unmodelled dynamics)"] if kind == "fopdt" else []
    options += [] if drift_kept else ["drift=true (a slow drift)"]
    options.append("a longer record")
    return (
        f"the residuals are not white (autocorrelation {check['worst']:+.2f} at lag "
        f"{check['worst_lag']}, {check['outside']} of {check['lags']} lags outside "
        f"±{check['band']:.2g}): likely {cause}; try {', '.join(options)}"
    )
