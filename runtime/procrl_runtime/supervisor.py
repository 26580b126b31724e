"""What a deployed control loop does with each sample: the learned controller when the
measurements can be trusted, the held input or the tuned PI when they cannot.

:class:`Supervisor` has no I/O: ``procrl-serve`` reads the plant, hands the reading to
:meth:`Supervisor.decide`, writes the input it returns and reports with
:meth:`Supervisor.applied` whether the write went through. Every rule lives here, so
it is tested without a server. Imports no torch.

The rules, per sample:

- no value (a failed or timed-out read, a lost connection, a bad OPC UA status), a
  non-finite output or set-point: hold the input the plant has; nothing is written
  while nothing has been applied;
- an output outside ``y_range`` (a sensor fault): hold;
- with the PI fallback, an output outside the range the controller was trained at
  (``trained_range``): the PI acts until the output is back;
- a set-point outside ``setpoint_range`` (what the controller was trained for): clip it;
- otherwise the learned controller; a non-finite input from it: hold, or the PI;
- every input is clipped to the controller's bounds and is finite;
- when the controller's drift monitor (:class:`procrl.runtime.DriftMonitor`) finds that its internal
  model no longer matches the plant, the sample says so (``model_drift``); the input
  is the controller's all the same.

The input the plant holds is read with every sample: when it is not the one last
written (a restarted server, an operator's move), the loop continues from it
(``u_changed``). After any sample where the learned controller did not act, or where
its input did not reach the plant, its window and past inputs are stale: the next
good sample restarts them from that sample and the input the plant has
(:meth:`OnnxController.resume`), so it takes over without a bump. A controller with
an internal model moves its model on the held input through a sensor fault
(:meth:`OnnxController.hold`) and keeps it on resuming when the plant got nothing else;
otherwise the model restarts at rest at the input the plant has. The PI starts from
the input the plant has and the previous sample's error (:meth:`PIController.track`),
so it takes over without a bump too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from procrl_runtime.controller import OnnxController
from procrl_runtime.pi import DecentralisedPI, PIController

RL, PI, HOLD = "rl", "pi", "hold"  # who chose the input of a sample
MODEL_DRIFT = "model_drift"  # the sample's event while the drift monitor flags the model
# a new controller file taken over before the sample, or refused (procrl.deploy.handover)
REPLACED, REFUSED = "controller_replaced", "controller_refused"
# the events of a sample that are not faults (its reading and input are good)
NOT_FAULTS = frozenset({"resumed", MODEL_DRIFT, REPLACED, REFUSED})
FALLBACKS = ("hold", "pi")
# |u read - u written| within this fraction of the input span is the same input (a u
# node of single precision rounds what was written)
U_TOLERANCE = 1e-6


TRAINED_MARGIN = 0.1  # the outputs a controller is trusted at: its set-points ± 10 %
PLAUSIBLE_MARGIN = 1.0  # plausible outputs by default: its set-points ± their width


def widened(bounds: tuple[float, float], fraction: float) -> tuple[float, float]:
    """``(low, high)`` widened on each side by ``fraction`` of its width."""
    low, high = bounds
    return low - fraction * (high - low), high + fraction * (high - low)


def finite(value: Any) -> bool:
    """A number, or an array of them, with every value finite (None: not finite)."""
    return value is not None and bool(np.all(np.isfinite(value)))


def _inside(value: Any, low: float, high: float) -> bool:
    return bool(np.all((low <= np.asarray(value)) & (np.asarray(value) <= high)))


@dataclass(frozen=True)
class Reading:
    """One sample as read: values, or why there are none (``problem``). Numbers for a
    controller of one loop; arrays (one value per output, input or extra measurement)
    for one of several."""

    y: Any = None
    setpoint: Any = None
    problem: str | None = None  # e.g. "read_timeout", "disconnected", "bad_status"
    u: Any = None  # the input(s) the plant holds now, when read too
    y_aux: Any = None  # the measured outputs without a set-point (several loops only)


@dataclass
class Decision:
    """The input to write (``u`` None: nothing to write) and what happened."""

    u: Any
    source: str
    setpoint: Any = None  # the set-point used (clipped)
    u_before: Any = None  # the input the plant had before this sample
    events: list[str] = field(default_factory=list)
    # the drift monitor's statistic after this sample, per output (None: not updated)
    drift: Any = None

    @property
    def status(self) -> str:
        return ";".join(self.events) if self.events else "ok"


class Supervisor:
    """The per-sample rules (module docstring) around one exported controller.

    Parameters
    ----------
    controller : OnnxController
    y_range : (low, high)
        Plausible outputs [y unit], every tracked output's; outside them the
        measurement is taken for a fault.
    setpoint_range : (low, high)
        The set-points the controller was trained for [y unit], every output's.
    trained_range : (low, high), optional
        Outputs the controller is trusted at (default: ``setpoint_range`` widened by 10 %
        of its width on each side); outside them the PI fallback acts.
    fallback : {"hold", "pi"}
    pi : PIController or DecentralisedPI, optional
        Required with ``fallback="pi"``.
    u_start : float or array, optional
        The input(s) the plant has when the loop starts (read from it); None if unknown.
    start : {"bumpless", "rest"}
        ``bumpless``: the first good sample restarts the controller at ``u_start``;
        ``rest``: the controller starts as a training episode does (``u_{-1} = 0``).
    """

    def __init__(
        self,
        controller: OnnxController,
        *,
        y_range: tuple[float, float],
        setpoint_range: tuple[float, float],
        trained_range: tuple[float, float] | None = None,
        fallback: str = "hold",
        pi: PIController | DecentralisedPI | None = None,
        u_start: Any = None,
        start: str = "bumpless",
    ) -> None:
        if fallback not in FALLBACKS:
            raise ValueError(f"fallback={fallback!r} must be one of {', '.join(FALLBACKS)}")
        if fallback == "pi" and pi is None:
            raise ValueError("fallback=pi needs the tuned PI")
        if start not in ("bumpless", "rest"):
            raise ValueError(f"start={start!r} must be bumpless or rest")
        if trained_range is None:
            trained_range = widened(setpoint_range, TRAINED_MARGIN)
        ranges = (("y_range", y_range), ("setpoint_range", setpoint_range))
        for name, (low, high) in (*ranges, ("trained_range", trained_range)):
            if not low <= high:
                raise ValueError(f"{name}=[{low}, {high}]: low must not exceed high")
        self.trained_range = trained_range
        self.controller, self.pi, self.fallback = controller, pi, fallback
        self.y_range, self.setpoint_range = y_range, setpoint_range
        self.u_min, self.u_max = controller.u_min, controller.u_max
        self.u_applied = self._clip(u_start) if finite(u_start) else None  # else: unknown
        # what the controller continues from when nothing was applied: its start inputs
        self._u_rest = self._clip(controller.u_rest)
        self._aux = controller.vector and bool(controller.signals["y_aux"])  # reads y_aux
        controller.reset()
        self._fresh = start == "rest"  # False: the next good sample resumes the controller
        # whether the controller's internal model has seen every input the plant got since
        # it last acted (holds only): a resume then keeps the model
        self._followed = self._fresh
        self._pending: Decision | None = None
        self._previous: tuple[float, float] | None = None  # (y, setpoint) of the last sample

    def decide(self, reading: Reading) -> Decision:
        """The input for this sample (call :meth:`applied` after writing it)."""
        changed = self._take_plant_input(reading.u)
        decision = Decision(u=None, source=HOLD, u_before=self.u_applied)
        if changed:
            decision.events.append("u_changed")
        self._pending = decision
        previous, self._previous = self._previous, None
        if reading.problem is not None:
            return self._hold(decision, reading.problem)
        y, setpoint, aux = reading.y, reading.setpoint, reading.y_aux
        if not finite(y) or (self._aux and not finite(aux)):
            return self._hold(decision, "y_nonfinite")
        if not finite(setpoint):
            return self._hold(decision, "setpoint_nonfinite")
        low, high = self.setpoint_range
        if not _inside(setpoint, low, high):
            decision.events.append("setpoint_clipped")
            setpoint = self._clip_to(setpoint, low, high)
        decision.setpoint = setpoint
        if not _inside(y, *self.y_range):  # a sensor fault: nobody acts on it
            return self._hold(decision, "y_out_of_range")
        self._previous = (y, setpoint)  # a measurement the PI may continue from
        if self.fallback == "pi" and not _inside(y, *self.trained_range):
            decision.events.append("y_outside_training")
            return self._fall_back(decision, y, setpoint, previous)
        extra = {"y_aux": aux} if self._aux else {}
        if not self._fresh:
            u_now = self._u_rest if self.u_applied is None else self.u_applied
            self.controller.resume(
                y=y, setpoint=setpoint, u=u_now, keep_model=self._followed, **extra
            )
            decision.events.append("resumed")
        u = self.controller.step(y=y, setpoint=setpoint, **extra)
        self._followed = True  # the controller applies (or holds) every input from here
        if not finite(u):
            decision.events.append("controller_nonfinite")
            return self._fall_back(decision, y, setpoint, previous)
        self._fresh = True
        decision.u, decision.source = self._clip(u), RL
        monitor = self.controller.drift
        if monitor is not None:  # what it says of the model; the input stays the controller's
            decision.drift = (
                monitor.statistic.copy() if self.controller.vector else float(monitor.statistic[0])
            )
            if monitor.flagged:
                decision.events.append(MODEL_DRIFT)
        return decision

    def replace(
        self, controller: OnnxController, pi: PIController | DecentralisedPI | None = None
    ) -> None:
        """Hand the loop to ``controller`` (checked by :func:`procrl_runtime.handover.mismatch`)
        from the next sample: it resumes from the input the plant holds, its internal
        model restarted at rest there, so its first input continues without a bump.
        ``pi``: its tuned PI, the fallback from then on (None: the running one stays)."""
        controller.reset()
        self.controller = controller
        self._u_rest = self._clip(controller.u_rest)
        self._fresh = self._followed = False
        self.pi = pi or self.pi

    def applied(self, written: bool) -> None:
        """Whether the input of the last :meth:`decide` reached the plant."""
        decision, self._pending = self._pending, None
        if decision is None or decision.u is None:
            return
        if written:
            self.u_applied = decision.u
        else:
            decision.events.append("write_failed")
            self._fresh = self._followed = False  # its past inputs hold one the plant never got

    def _take_plant_input(self, u: Any) -> bool:
        """The input the plant holds, when read, is the one to continue from: after a
        restarted server, an operator's move or a write that did not land, it differs
        from the last one written (True), and the controller resumes from it."""
        if not finite(u):
            return False
        u = self._clip(u)
        tolerance = U_TOLERANCE * (self.u_max - self.u_min)
        if self.u_applied is not None and np.all(np.abs(u - self.u_applied) <= tolerance):
            return False
        changed = self.u_applied is not None
        self.u_applied, self._fresh, self._followed = u, False, False
        return changed

    def _hold(self, decision: Decision, event: str) -> Decision:
        decision.events.append(event)
        self._fresh = False
        decision.u = self.u_applied  # None: nothing applied yet, nothing to write
        if self.u_applied is None:
            self._followed = False
        else:  # the plant keeps this input for the sample: the controller's model too
            self.controller.hold(self.u_applied)
        return decision

    def _fall_back(
        self,
        decision: Decision,
        y: Any,
        setpoint: Any,
        previous: tuple[Any, Any] | None,
    ) -> Decision:
        """Hold, or the PI continued from the input the plant has and the previous
        sample's error (this one's after a gap: no proportional kick on taking over)."""
        self._fresh = self._followed = False
        decision.u = self.u_applied
        if self.fallback != "pi":
            return decision
        y_before, setpoint_before = previous or (y, setpoint)
        u_now = self._u_rest if self.u_applied is None else self.u_applied
        self.pi.track(y=y_before, setpoint=setpoint_before, u=u_now)
        u = self.pi.step(y=y, setpoint=setpoint)
        if finite(u):
            decision.u, decision.source = self._clip(u), PI
        return decision

    def _clip(self, u: Any) -> Any:
        """Inside the controller's input bounds: a float, or an array for several inputs."""
        return self._clip_to(u, self.u_min, self.u_max)

    @staticmethod
    def _clip_to(value: Any, low: Any, high: Any) -> Any:
        if np.ndim(value) == 0 and np.ndim(low) == 0:
            return min(max(float(value), low), high)
        return np.clip(np.asarray(value, dtype=float), low, high)
