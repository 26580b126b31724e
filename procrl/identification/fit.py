"""Output-error identification of a lag with dead time, the workflow of MATLAB's
``procest(data, 'P1D')`` with ``getcov``: the simulated (not one-step-predicted) output
fitted to the record by ``scipy.optimize.least_squares``, the dead time profiled over
whole samples with a fractional part (:mod:`procrl.identification.search`), the
parameters' covariance from the Jacobian, the fit judged on a held-out part of the
record and its residuals checked for whiteness (:mod:`procrl.identification.residuals`).

A record with gaps is fitted over its segments together, the simulation restarting at
each (:mod:`procrl.identification.segments`). A linear trend in the output (``drift``)
is a disturbance estimated with the model, not part of it: the plant file has none.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from procrl.identification.models import KINDS, LagModel
from procrl.identification.record import DataError, Record
from procrl.identification.result import Identification, judge, nrmse_fit
from procrl.identification.search import NUMERIC_ERRORS, Search, progress_bar
from procrl.identification.segments import Segments

__all__ = ["Identification", "identify", "nrmse_fit"]

GAIN_SIGNIFICANCE = 3.0  # |K| must exceed this many standard errors
SETTLING_LIMIT = 4.0  # the slowest time constant may not exceed this share of the record
DRIFT_SIGNIFICANCE = 3.0  # drift=auto keeps a trend beyond this many standard errors ...
# ... that moves the output over the fitted part by more than this share of its span
# (below it a noiseless record's rounding would pass for a trend)
DRIFT_RESOLUTION = 1e-6
DRIFT_MODES = {"true": True, "false": False, "auto": "auto"}
# model=auto reads a second lag shorter than this many sampling periods as none: its
# pole exp(-dt/τ2) < 5e-5 is not seen at the sampling period, and beside it the dead
# time trades against the lag (an SOPDT's θ is then barely determined), where the FOPDT
# pins it
NEGLIGIBLE_LAG = 0.1


def identify(
    record: Record,
    *,
    kind: str = "fopdt",
    validation_fraction: float = 0.3,
    max_dead_time: int | None = None,
    drift: bool | str = "auto",
    progress: Callable[[str], None] | None = None,
) -> Identification:
    """Fit a model of ``kind`` to the record's first ``1 - validation_fraction`` and judge
    it on the rest (simulated from the record's start, so the held-out part begins in the
    state the data left it; the held-out part may cut through a segment).

    Parameters
    ----------
    kind : {"fopdt", "sopdt", "auto"}
        The model; ``auto``: the one with the better held-out fit (Akaike's criterion on
        the estimation part when nothing is held out), the FOPDT where the SOPDT's second
        lag is under :data:`NEGLIGIBLE_LAG` periods.
    validation_fraction : float in [0, 0.5]
        Share of the record's end held out from the fit.
    max_dead_time : int >= 0 or None
        Largest dead time profiled [samples]; None: a fifth of the estimation part, at most 100.
    drift : {True, False, "auto"}
        A linear trend in the output, ``bias + slope · t + G u`` (``t`` the time over the
        kept samples), fitted with the model: always, never (the plain output-error fit),
        or kept where its slope exceeds :data:`DRIFT_SIGNIFICANCE` standard errors and
        lowers Akaike's criterion (the trend's own 2 included).
    progress : callable or None
        Where a record over :data:`~procrl.identification.search.PROGRESS_SAMPLES`
        announces its search (one line), a bar on stderr then following it.

    Raises
    ------
    DataError
        In one line, for a record or option the fit cannot use, and for any numeric
        failure inside it.
    """
    mode, estimation, most = _options(record, kind, validation_fraction, max_dead_time, drift)
    kinds = KINDS if kind == "auto" else (kind,)
    try:
        fits = _identify(record, kinds, estimation, most, mode, progress)
    except DataError:
        raise
    except NUMERIC_ERRORS as error:
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise DataError(
            f"data={record.source}: the fit failed numerically ({reason}); check the "
            "record's units and scale, or give a shorter max_dead_time"
        ) from None
    if len(fits) == 1:
        return fits[0]
    fopdt = next((f for f in fits if f.model.kind == "fopdt"), None)
    if validation_fraction > 0 and all(f.fit_validation is not None for f in fits):
        best = max(fits, key=lambda f: f.fit_validation)
    else:
        best = min(fits, key=lambda f: f.aic)
    second_lag = best.model.time_constants[1:]
    if fopdt is not None and second_lag and second_lag[0] < NEGLIGIBLE_LAG * record.dt:
        return fopdt
    return best


def _options(record: Record, kind, validation_fraction, max_dead_time, drift):
    """``(drift mode, estimation samples, longest dead time)``, or the option's refusal."""
    if kind not in (*KINDS, "auto"):
        raise DataError(f"model={kind} is not a model procrl fits: give fopdt, sopdt or auto")
    if not 0.0 <= validation_fraction <= 0.5:
        raise DataError(f"validation_fraction must lie in [0, 0.5], got {validation_fraction}")
    known = isinstance(drift, bool | str) and str(drift).lower() in DRIFT_MODES
    if not known:
        raise DataError(f"drift must be true, false or auto, got {drift!r}")
    estimation = record.samples - round(validation_fraction * record.samples)
    most = max_dead_time if max_dead_time is not None else min(estimation // 5, 100)
    if isinstance(most, bool) or not isinstance(most, int) or most < 0:
        raise DataError(f"max_dead_time must be a whole number of samples >= 0, got {most!r}")
    return DRIFT_MODES[str(drift).lower()], estimation, most


def _identify(record, kinds, estimation, most, mode, progress) -> list[Identification]:
    """The fits of ``kinds`` that the record supports (the first refusal when none)."""
    data = Segments.of(record)
    # the candidate fits at most: a profile screens 12 dead times and tries 2 fractions;
    # drift=auto tries the trend at 3 and, where it is kept, profiles again
    fits = {"fopdt": min(most + 1, 12) + 2, "sopdt": 14 if "sopdt" in kinds else 0}
    if mode == "auto":
        fits = {k: (2 * count + 5) if k in kinds else count for k, count in fits.items()}
    bar = progress_bar(record, fits, progress)
    try:
        search = Search(data.head(estimation), record, bar)
        start, fopdt = _choose(search, data, "fopdt", range(most + 1), mode, None, "fopdt" in kinds)
        results = [fopdt] if fopdt is not None else []
        if "sopdt" in kinds:
            # two lags read part of a dead time as lag: up to one sample over the fopdt's
            delays = range(start.model.delay_samples + 2)
            results.append(_choose(search, data, "sopdt", delays, mode, start, True)[1])
    finally:
        if bar is not None:
            bar.close()
    kept, refusals = [], []
    for fit in results:
        try:
            _refuse(fit.model, fit.std, record)
            kept.append(fit)
        except DataError as refusal:
            refusals.append(refusal)
    if not kept:
        raise refusals[0]
    return kept


def _choose(search: Search, data: Segments, kind, delays, mode, start, judged: bool):
    """``(candidate, fit)``: the best ``kind`` over ``delays`` (the next kind's start)
    and its judged fit (None unless ``judged``), the drift decided by ``mode``: with
    ``auto``, a trend fitted beside the plain fit's dead time, and where it is kept, the
    search again with the trend throughout."""
    first = search.profile(kind, delays, drift=mode is True, start=start)
    if not judged:
        return first, None
    record, estimation = search.record, search.data.samples
    plain = judge(first, data, record, estimation, mode)
    if mode != "auto":
        return first, plain
    n = first.model.delay_samples
    near = [m for m in (n - 1, n, n + 1) if m in delays]
    trial = search.profile(kind, near, drift=True, start=first)
    trended = judge(trial, data, record, estimation, mode)
    if not _drifts(trended, plain, search.data):
        return first, replace(plain, drift=replace(trended.drift, kept=False))
    again = search.profile(kind, delays, drift=True, start=start)
    best = min((trial, again), key=lambda c: c.aic)
    return best, trended if best is trial else judge(best, data, record, estimation, mode)


def _drifts(trended: Identification, plain: Identification, data: Segments) -> bool:
    """Whether the trend of ``trended`` is kept: significant, paying its parameter in
    Akaike's criterion, and over the fitted part beyond the output's rounding."""
    slope, std = trended.drift.slope, trended.drift.std
    moved = abs(slope) * trended.model.dt * data.samples
    return (
        abs(slope) > DRIFT_SIGNIFICANCE * std
        and trended.aic < plain.aic
        and moved > DRIFT_RESOLUTION * float(np.ptp(data.y))
    )


def _refuse(model: LagModel, std: dict[str, float], record: Record) -> None:
    """A model the record does not support: a lag slower than the record can show (the
    process may be integrating or unstable), or a gain within its noise."""
    duration = record.dt * record.samples
    slowest = max(model.time_constants)
    if slowest > SETTLING_LIMIT * duration:
        raise DataError(
            f"data={record.source}: the fitted time constant {slowest:.4g} is over "
            f"{SETTLING_LIMIT:g}× the record's {duration:g} (the response never settles: an "
            "integrating or unstable process, or a record too short); record until the "
            "output settles after each step"
        )
    if not abs(model.gain) > GAIN_SIGNIFICANCE * std["gain"]:
        raise DataError(
            f"data={record.source}: the fitted gain {model.gain:.4g} ± {std['gain']:.3g} is "
            f"not significant (under {GAIN_SIGNIFICANCE:g} standard errors); move the input "
            "further or for longer so the output's response stands out of its noise"
        )
