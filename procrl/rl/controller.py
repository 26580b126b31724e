"""A trained controller, loadable without hydra or the training code: reset, then step."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import torch
from torch import nn

from procrl.files import BEST_FILE, write_atomic
from procrl.rl.networks import ACTOR_UNNAMED, Dims, NetworkSpec
from procrl_runtime import (
    InternalModel,
    OperatingPoint,
    StateWindow,
    checked_sample,
    model_features,
    model_from_dict,
    monitor_for,
)


def save_atomic(obj: object, path: str | Path) -> None:
    """``torch.save`` that never leaves a torn file, even if the process is killed."""
    write_atomic(path, lambda stream: torch.save(obj, stream))


FORMAT = "procrl.controller"
# 3 adds "operating_point" (the plant's units), 2 "structure" (the internal model)
VERSION = 3
READS = (1, 2, 3)


class Controller:
    """The trained actor with the window and input history that training built for it,
    and the internal model and trim it was trained in (``model``; None: the actor alone).

    A controller of a plant with an operating point (an identified plant) speaks the
    plant's units: ``step(y=<PV>, setpoint=<SP>)`` returns the OP, within ``u_min`` …
    ``u_max``; inside, everything runs in deviations from :attr:`operating_point`.

    Examples
    --------
    >>> ctrl = Controller.load("outputs/<run>")  # doctest: +SKIP
    >>> ctrl.reset()                              # doctest: +SKIP
    >>> u = ctrl.step(y=0.0, setpoint=3.0)        # doctest: +SKIP
    """

    def __init__(
        self,
        actor: nn.Module,
        spec: NetworkSpec,
        dims: Dims,
        metadata: dict | None = None,
        model: InternalModel | None = None,
        operating_point: OperatingPoint | None = None,
    ) -> None:
        self.actor = actor.eval()
        self.spec, self.dims = spec, dims
        self.metadata = dict(metadata or {})
        self.model = model
        # whether the model still matches the plant (DriftMonitor); control does not read it
        self.drift = monitor_for(model, self.metadata.get("noise_std", 0.0))
        self.vector = dims.n_u > 1 or dims.n_features - model_features(model) > 2
        if operating_point is not None and self.vector:
            raise ValueError("an operating point is a one-loop controller's")
        self.operating_point = operating_point
        self._point = operating_point or OperatingPoint()  # zeros: deviations are the units
        self.state = StateWindow(
            dims.window,
            dims.d_a,
            spec.window_padding,
            n_features=dims.n_features,
            n_u=dims.n_u,
            u_start=dims.u_start,
        )
        self.reset()

    @property
    def d_y(self) -> int:
        return self.dims.window - 1

    @property
    def d_a(self) -> int:
        return self.dims.d_a

    @property
    def u_min(self):
        """The actuator's lower limit in the plant's units (one per input)."""
        return self._point.plant_u(self.dims.u_min) if not self.vector else self.dims.u_min

    @property
    def u_max(self):
        """The actuator's upper limit in the plant's units (one per input)."""
        return self._point.plant_u(self.dims.u_max) if not self.vector else self.dims.u_max

    def reset(self) -> None:
        """Plant at rest: history cleared, past inputs zero (the model at rest, no trim)."""
        self.state.reset()
        if self.model is not None:
            self.model.reset()
        if self.drift is not None:
            self.drift.reset()

    def step(self, *, y, setpoint, y_aux=None):
        """The input ``u_t`` for the measured output ``y_t`` and set-point ``sp_t``.

        A plant with several outputs or inputs takes arrays and returns one: ``y`` and
        ``setpoint`` one value per tracked output, ``y_aux`` the measured outputs without
        a set-point (an ODE plant's ``measured`` beyond ``tracked``), in the plant's order.
        """
        if self.vector:
            return self._step_vector(y, setpoint, y_aux)
        if not (math.isfinite(y) and math.isfinite(setpoint)):
            raise ValueError(
                f"Controller.step needs finite numbers, got y={y}, setpoint={setpoint}"
            )
        y, setpoint = self._point.deviation(y=y, setpoint=setpoint)
        self.state.push(y=y, setpoint=setpoint, model=self.model)
        if self.drift is not None:
            self.drift.update(y=y, y_model=self.model.y_model, setpoint=setpoint)
        # copies (float32): the state's arrays move on in place at the next sample
        inputs = [torch.tensor(self.state.window)]
        if self.dims.d_a:
            inputs.append(torch.tensor(self.state.u_history))
        with torch.no_grad():
            u = self.actor(*inputs).clamp(self.dims.u_low, self.dims.u_high)
        u_value = float(u.reshape(-1)[0])
        self.state.record(u_value)
        if self.model is not None:
            self.model.advance(y=y, setpoint=setpoint, u=u_value)
        return self._point.plant_u(u_value)

    def _step_vector(self, y, setpoint, y_aux) -> np.ndarray:
        y, setpoint, y_aux = checked_sample(
            "Controller.step", self.dims.n_features, y, setpoint, y_aux
        )
        self.state.push(y=y, setpoint=setpoint, model=self.model, y_aux=y_aux)
        if self.drift is not None:
            self.drift.update(y=y, y_model=self.model.y_model, setpoint=setpoint)
        inputs = [torch.tensor(self.state.window)]
        if self.dims.d_a:
            inputs.append(torch.tensor(self.state.u_history))
        with torch.no_grad():
            u = self.actor(*inputs).clamp(self.dims.u_low, self.dims.u_high)
        u_value = u.reshape(-1).double().numpy()
        self.state.record(u_value)
        if self.model is not None:
            self.model.advance(y=y, setpoint=setpoint, u=u_value)
        return u_value

    def save(self, path: str | Path) -> None:
        """Write the controller file (atomically)."""
        save_atomic(
            {
                "format": FORMAT,
                "version": VERSION,
                "network": self.spec.as_dict(),
                "dims": self.dims.as_dict(),
                "state_dict": self.actor.state_dict(),
                "metadata": self.metadata,
                # None: the actor alone (files without the key were trained so)
                "structure": None if self.model is None else self.model.as_dict(),
                # None: deviations are the plant's units (files without the key)
                "operating_point": (
                    None if self.operating_point is None else self.operating_point.as_dict()
                ),
            },
            path,
        )

    @classmethod
    def load(cls, path: str | Path) -> Controller:
        """Load ``controller.pt`` from a run directory, or a controller file itself."""
        path = Path(path)
        if path.is_dir():
            path = path / BEST_FILE
        if not path.is_file():
            raise FileNotFoundError(
                f"no controller file at {path}: give a run directory of procrl.train "
                f"(it holds {BEST_FILE}) or the path of a controller file"
            )
        try:
            content = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as error:
            raise ValueError(
                f"{path} is not a readable procrl controller file (truncated or foreign?): "
                f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"
            ) from None
        if not isinstance(content, dict) or content.get("format") != FORMAT:
            raise ValueError(f"{path} is not a procrl controller file (no '{FORMAT}' header)")
        if content.get("version") not in READS:
            raise ValueError(
                f"{path} has controller format version {content.get('version')}; this procrl "
                f"reads versions {', '.join(map(str, READS))}: load it with the procrl that "
                "trained it, or a newer one"
            )
        # critic_layers (files of procrl 0.1.0) shaped only the critic, not the saved actor
        content["network"].pop("critic_layers", None)
        content["network"].setdefault("actor", ACTOR_UNNAMED)
        for name, fields in (("network", NetworkSpec), ("dims", Dims)):
            unknown = sorted(set(content[name]) - {f.name for f in dataclasses.fields(fields)})
            if unknown:
                raise ValueError(
                    f"{path} was saved by a procrl with {name} fields this one does not "
                    f"know ({', '.join(unknown)}): load it with the procrl that trained it, "
                    f"or a newer one"
                )
        spec, dims = NetworkSpec(**content["network"]), Dims(**content["dims"])
        actor = spec.make_actor(dims)
        # some procrl 0.1.0 files hold the scaling constants in the state dict: not weights
        state = {k: v for k, v in content["state_dict"].items() if ".scaling." not in f".{k}"}
        try:
            actor.load_state_dict(state)
        except RuntimeError as error:  # weights of another architecture than the header's
            raise ValueError(
                f"{path}: its weights do not fit the actor its header describes "
                f"({str(error).splitlines()[-1].strip()}): load it with the procrl that "
                "trained it"
            ) from None
        structure = content.get("structure")
        try:
            model = None if structure is None else model_from_dict(structure)
        except (TypeError, ValueError) as error:
            raise ValueError(f"{path}: its internal model cannot be read ({error})") from None
        try:
            point = OperatingPoint.from_dict(content.get("operating_point"))
        except (TypeError, ValueError) as error:
            raise ValueError(f"{path}: its operating point cannot be read ({error})") from None
        return cls(actor, spec, dims, content.get("metadata"), model, point)
