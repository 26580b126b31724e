"""Controllers from outside procrl, judged as a run's controller is:
``python -m procrl.evaluate controller=<spec> plant=<plant>``.

``<spec>`` is one of

- ``pi:kp=<kp>,ki=<ki>``: procrl's PI (velocity form, no windup) with those gains,
  within the plant's input bounds: a DCS's PID as the site tuned it;
- ``<file>.onnx``: a controller exported by ``python -m procrl.export``, run by the
  runtime (:class:`procrl_runtime.OnnxController`);
- ``<module>:<Class>`` or ``<path/to/file.py>:<Class>``: a class of the user's, built
  with no arguments once per episode, with ``reset()`` and ``step(y=…, setpoint=…)``
  returning the input (procrl's ``Controller`` interface: numbers for one loop, arrays
  for several).

Each episode's controller is wrapped in :class:`Checked`, which turns an exception, a
non-number or an input of the wrong shape into one line naming the episode and the
step (:class:`OutsideControllerError`).
"""

from __future__ import annotations

import importlib
import importlib.util
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from procrl_runtime import OnnxController, PIController

PI_PREFIX = "pi:"


class OutsideControllerError(ValueError):
    """A controller given by ``controller=`` that cannot be built or misbehaves."""


@dataclass(frozen=True)
class Outside:
    """A controller from outside procrl: ``build()`` makes one for an episode."""

    spec: str
    name: str  # its label in tables, figures and metrics.json
    kind: str  # "pi", "onnx" or "class"
    build: Callable[[], Any]
    n_u: int = 1
    gains: dict = field(default_factory=dict)  # a PI's kp and ki

    point: Any = None  # the plant's units (an identified plant), which the controller speaks

    def make(self, episode: int) -> Checked:
        """The controller of episode ``episode`` (0-based), checked at every step."""
        try:
            controller = self.build()
        except Exception as error:  # the user's constructor: any exception is theirs
            raise OutsideControllerError(
                f"controller={self.spec}: building it raised {type(error).__name__}: {error}"
            ) from None
        return Checked(controller, episode, self.spec, self.n_u, self.point)

    def record(self) -> dict:
        """What ``metrics.json`` keeps of it."""
        return {"spec": self.spec, "name": self.name, "kind": self.kind, **self.gains}


class Checked:
    """One episode's controller: its ``reset`` and ``step`` with every failure named by
    episode (1-based, as the tables count them) and step."""

    def __init__(
        self, controller: Any, episode: int, spec: str, n_u: int, point: Any = None
    ) -> None:
        self.controller, self.episode, self.spec, self.n_u = controller, episode, spec, n_u
        self.t = 0
        # a plant's units (its own, or an exported file's): the rollout gives it those units
        self.operating_point = getattr(controller, "operating_point", None) or point

    def _where(self) -> str:
        return f"controller={self.spec}: episode {self.episode + 1}, step {self.t}"

    def reset(self) -> None:
        self.t = 0
        try:
            self.controller.reset()
        except Exception as error:  # the user's code: any exception is theirs
            raise OutsideControllerError(
                f"{self._where()}: reset() raised {type(error).__name__}: {error}"
            ) from None

    def step(self, *, y: Any, setpoint: Any) -> Any:
        try:
            u = self.controller.step(y=y, setpoint=setpoint)
        except Exception as error:  # the user's code: any exception is theirs
            raise OutsideControllerError(
                f"{self._where()}: step(y={_shown(y)}, setpoint={_shown(setpoint)}) raised "
                f"{type(error).__name__}: {error}"
            ) from None
        u = self._checked(u)
        self.t += 1
        return u

    def _checked(self, u: Any) -> Any:
        try:
            values = np.asarray(u, dtype=np.float64)
        except (TypeError, ValueError):
            values = None
        if values is None or values.dtype.kind not in "fiu":
            raise OutsideControllerError(f"{self._where()}: step returned {u!r}, not a number")
        if values.size != self.n_u or (self.n_u == 1 and values.ndim > 1):
            raise OutsideControllerError(
                f"{self._where()}: step returned {values.size} values "
                f"(shape {list(values.shape)}); the plant has {self.n_u} input(s)"
            )
        if not np.all(np.isfinite(values)):
            raise OutsideControllerError(
                f"{self._where()}: step returned {values.tolist()}, not a finite number"
            )
        return float(values.reshape(-1)[0]) if self.n_u == 1 else values.reshape(-1)


def _shown(value: Any) -> str:
    values = np.atleast_1d(np.asarray(value, dtype=float))
    if values.size == 1:
        return f"{values[0]:.6g}"
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"


def outside_controller(spec: str, plant: Any, point: Any = None) -> Outside:
    """The controller ``spec`` names (module docstring), for ``plant``; ``point``: the
    plant's operating point, whose units the controller speaks (None: its model's)."""
    spec = str(spec).strip()
    n_u = int(getattr(plant, "n_u", 1))
    if spec.startswith(PI_PREFIX):
        return replace(_pi(spec, plant, n_u, point), point=point)
    if spec.endswith(".onnx"):
        path = Path(spec)
        if not path.is_file():
            raise OutsideControllerError(f"controller={spec}: no such file")
        try:
            OnnxController.load(path)  # refused here, not in the first episode
        except (ValueError, ImportError) as error:
            raise OutsideControllerError(f"controller={spec}: {error}") from None
        name = f"{path.resolve().parent.name}/{path.stem}"  # the run's folder and the file
        return Outside(spec, name, "onnx", lambda: OnnxController.load(path), n_u, point=point)
    target, _, name = spec.rpartition(":")
    if not target or not name.isidentifier():
        raise OutsideControllerError(
            f"controller={spec!r}: give a class as <module>:<Class> or <file.py>:<Class>, "
            "an exported <file>.onnx, or a PI as pi:kp=<kp>,ki=<ki>"
        )
    cls = getattr(_module(spec, target), name, None)
    if not callable(cls):
        raise OutsideControllerError(f"controller={spec}: {target} has no class {name!r}")
    missing = [m for m in ("reset", "step") if not callable(getattr(cls, m, None))]
    if missing:
        raise OutsideControllerError(
            f"controller={spec}: {name} has no {' or '.join(missing)}(): a controller has "
            "reset() and step(y=…, setpoint=…) returning the input"
        )
    return Outside(spec, name, "class", cls, n_u, point=point)


def _module(spec: str, target: str):
    """The module ``target`` names: a ``.py`` file by its path, else an importable name."""
    if target.endswith(".py"):
        path = Path(target)
        if not path.is_file():
            raise OutsideControllerError(f"controller={spec}: no such file {target}")
        module_name = f"procrl_outside_{path.stem}"
        found = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(found)
        sys.modules[module_name] = module  # dataclasses and pickling look it up there
        loader = found.loader
    else:
        module, loader = None, None
    try:
        if loader is not None:
            loader.exec_module(module)
            return module
        return importlib.import_module(target)
    except Exception as error:  # the user's module: any exception on import is theirs
        raise OutsideControllerError(
            f"controller={spec}: importing {target} raised {type(error).__name__}: {error}"
        ) from None


def _pi(spec: str, plant: Any, n_u: int, point: Any) -> Outside:
    if n_u != 1:
        raise OutsideControllerError(
            f"controller={spec}: a PI by its gains is for a plant of one loop; this one "
            f"has {n_u} inputs"
        )
    gains: dict[str, float] = {}
    for part in spec.removeprefix(PI_PREFIX).split(","):
        key, _, value = part.partition("=")
        try:
            gains[key.strip()] = float(value)
        except ValueError:
            gains[key.strip()] = math.nan
    if set(gains) != {"kp", "ki"} or not all(math.isfinite(v) for v in gains.values()):
        raise OutsideControllerError(
            f"controller={spec}: give both gains as numbers, e.g. pi:kp=0.5,ki=0.1"
        )
    u0 = 0.0 if point is None else point.u  # in the plant's units, from its operating point
    low, high = float(plant.u_min) + u0, float(plant.u_max) + u0
    kp, ki = gains["kp"], gains["ki"]
    try:
        PIController(kp, ki, low, high, u_start=u0)
    except ValueError as error:
        raise OutsideControllerError(f"controller={spec}: {error}") from None
    name = f"PI (kp {kp:g}, ki {ki:g})"
    return Outside(spec, name, "pi", lambda: PIController(kp, ki, low, high, u_start=u0), 1, gains)
