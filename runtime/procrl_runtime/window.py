"""The RL state the actor reads, one sample at a time (:class:`StateWindow`), and the
check of one sample of a controller of several loops (:func:`checked_sample`)."""

from __future__ import annotations

import numpy as np

from procrl_runtime.metadata import PADDINGS


class StateWindow:
    """The RL state the actor reads, one sample at a time, in the float32 arrays the
    network takes: ``window [1, d_y + 1, n_features]``, the features of each sample
    oldest first, and ``u_history [1, d_a, n_u]``, ``u_{t-d_a} … u_{t-1}``.

    A sample's features are ``(y, sp - y)`` for one loop (or the internal model's
    ``(ŷ, ê)``); for several outputs ``(y_1 … y_n, e_1 … e_n)`` then the measured
    outputs without a set-point (``y_aux``). Before the first sample the window holds
    zeros (``padding="rest"``) or that sample repeated (``"same"``), the past inputs the
    start's (zero, or an ODE plant's ``u0``). The methods take numbers for one loop and
    arrays for several.

    Training builds this state with TorchRL transforms (``procrl.plant.transforms``),
    which a target without torch cannot run: hence this numpy form, stepped by
    :class:`procrl.rl.controller.Controller` and :class:`OnnxController`. The arrays
    change in place (an ONNX I/O binding holds their memory).
    """

    def __init__(
        self,
        window: int,
        d_a: int,
        padding: str,
        *,
        n_features: int = 2,
        n_u: int = 1,
        u_start: float | tuple[float, ...] = 0.0,
    ) -> None:
        if padding not in PADDINGS:
            raise ValueError(f"window_padding must be one of {PADDINGS}, got {padding!r}")
        self.padding = padding
        self.window = np.zeros((1, window, n_features), dtype=np.float32)
        self.u_history = np.zeros((1, d_a, n_u), dtype=np.float32)
        # the inputs before the start: at rest at zero, or at an ODE plant's u0
        self.u_start = np.broadcast_to(np.asarray(u_start, dtype=np.float32), (n_u,)).copy()
        self.reset()

    def reset(self) -> None:
        """Before an episode's first sample: no window yet, past inputs at the start's."""
        self._started = False
        self.u_history[:] = self.u_start

    @staticmethod
    def features(y, setpoint, model=None, y_aux=None):
        """One sample's features in float64 (rounded to float32 when stored, as
        torch.tensor): a ``(float, float)`` for one loop, an array for several."""
        if np.ndim(y) == 0 and y_aux is None:
            if model is None:
                return float(y), float(setpoint) - float(y)
            return model.features(y=y, setpoint=setpoint)
        y, setpoint = np.asarray(y, dtype=np.float64), np.asarray(setpoint, dtype=np.float64)
        first, second = (
            (y, setpoint - y) if model is None else model.features(y=y, setpoint=setpoint)
        )
        aux = [] if y_aux is None else [np.asarray(y_aux, dtype=np.float64)]
        if aux and getattr(model, "model_aux", False):  # the model's, not the measured
            aux = [model.aux_model]
        return np.concatenate([first, second, *aux])

    def push(self, *, y, setpoint, model=None, y_aux=None) -> None:
        """Add the sample of ``y_t`` and ``sp_t`` (and ``y_aux``), dropping the oldest."""
        sample = self.features(y, setpoint, model, y_aux)
        window = self.window[0]
        if not self._started:
            window[:] = 0.0 if self.padding == "rest" else sample
            self._started = True
        else:
            window[:-1] = window[1:]
        window[-1] = sample

    def record(self, u) -> None:
        """Add the input(s) ``u_t`` applied (clipped) for the last pushed sample."""
        history = self.u_history[0]
        if history.shape[0]:
            history[:-1] = history[1:]
            history[-1] = u

    def resume(self, *, y, setpoint, u, model=None, y_aux=None) -> None:
        """The loop held at ``y`` by ``u``: every sample in the window this one, every
        past input ``u``."""
        self.window[0][:] = self.features(y, setpoint, model, y_aux)
        self._started = True
        self.u_history[:] = u


# --- the drift monitor ------------------------------------------------------------------


def checked_sample(who: str, n_features: int, y, setpoint, y_aux=None):
    """``(y, setpoint, y_aux)`` of one sample of a controller with several outputs or
    inputs as float64 arrays, checked: sizes that fit ``n_features`` (2 per tracked
    output, one per ``y_aux``) and finite values; a ``ValueError`` naming them if not."""
    y = np.atleast_1d(np.asarray(y, dtype=np.float64))
    setpoint = np.atleast_1d(np.asarray(setpoint, dtype=np.float64))
    aux = np.zeros(0) if y_aux is None else np.atleast_1d(np.asarray(y_aux, dtype=np.float64))
    if y.shape != setpoint.shape or y.ndim != 1 or aux.size != n_features - 2 * y.size:
        raise ValueError(
            f"{who}: this controller reads {n_features} features a sample, 2 per tracked "
            f"output and one per y_aux; got {y.size} y, {setpoint.size} setpoint and "
            f"{aux.size} y_aux values"
        )
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(setpoint)) and np.all(np.isfinite(aux))):
        raise ValueError(
            f"{who} needs finite numbers, got y={y.tolist()}, setpoint={setpoint.tolist()}"
            + (f", y_aux={aux.tolist()}" if aux.size else "")
        )
    return y, setpoint, (aux if y_aux is not None else None)
