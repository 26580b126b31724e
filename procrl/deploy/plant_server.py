"""A procrl plant config simulated over OPC UA, for demos and tests:
``python -m procrl.plant_server [plant overrides] endpoint=opc.tcp://HOST:PORT/PATH
period=<s>`` (hydra config ``plant_server``).

The server, its nodes, faults, set-point changes and security are the runtime's
(:mod:`procrl_runtime.plant_server`, whose ``procrl-plant-server`` serves the plant a
controller records); what procrl adds is the plant: any procrl plant config stepped
by procrl's own process env (:func:`procrl.plant.env.make_process`, the one training
steps), with its measurement noise and step disturbances on the outputs and the
inputs. ``model=<run dir or controller.onnx>`` serves a controller's recorded plant
instead, as the runtime's command does.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

import hydra
from omegaconf import DictConfig

from procrl.cli import check_overrides
from procrl.files import CONF_DIR
from procrl_runtime.model_plant import ModelPlant, ModelPlantError
from procrl_runtime.opcua import check_command_line
from procrl_runtime.plant_server import PROG, run
from procrl_runtime.plant_settings import Plant, disturbances


class SimulatedPlant:
    """The plant env stepped one sample per call, with the configured faults.

    ``y`` is the measured output (a number) of a plant of one loop; of several, or of
    an ODE plant, ``measured`` holds every measured output (the tracked ones, then those
    without a set-point) and ``u`` every input. A plant with an operating point (an
    identified one) is served in its units: ``y`` and ``u`` are the PV and the OP, its
    model steps their deviations.
    """

    def __init__(self, cfg: DictConfig) -> None:
        import torch

        from procrl.plant.build import make_operating_point, make_plant
        from procrl.plant.disturbances import Disturbances
        from procrl.plant.env import make_process
        from procrl.plant.setpoints import PiecewiseConstantSetpoints

        torch.set_num_threads(1)
        self.spec = make_plant(cfg.plant)
        self.n_aux = int(getattr(self.spec, "n_aux", 0))
        self.n_u = int(getattr(self.spec, "n_u", 1))  # a SISO PlantSpec has one of each
        self.vector = getattr(self.spec, "n_y", 1) > 1 or self.n_u > 1 or self.n_aux > 0
        self.env = make_process(
            self.spec,
            PiecewiseConstantSetpoints(0.0, 0.0),  # the set-point is the OPC UA node's
            horizon=1,
            disturbances=Disturbances(**disturbances(cfg)),
            seed=int(cfg.seed),
        )
        self.state = self.env.reset()
        point = None if self.vector else make_operating_point(cfg.plant)
        self._y0, self._u0 = (point.y, point.u) if point is not None else (0.0, 0.0)
        u0 = getattr(self.spec, "u0", None)  # an ODE plant starts at rest at u0
        self.u = [float(v) for v in u0] if u0 is not None else [self._u0] * self.n_u
        self.u_min = [v + self._u0 for v in _per_input(self.spec.u_min, self.n_u)]
        self.u_max = [v + self._u0 for v in _per_input(self.spec.u_max, self.n_u)]

    @property
    def names(self) -> dict[str, list[str]]:
        """The node names of the outputs (``y``: tracked, ``y_aux``: measured without a
        set-point) and of the inputs (``u``)."""
        if not self.vector:
            return {"y": ["y"], "y_aux": [], "u": ["u"]}
        return {
            "y": list(self.spec.y_names),
            "y_aux": list(getattr(self.spec, "aux_names", ())),
            "u": list(self.spec.u_names),
        }

    @property
    def y(self) -> float:
        return float(self.state["y"][0]) + self._y0

    @property
    def measured(self) -> list[float]:
        """Every measured output: the tracked ones, then those without a set-point."""
        values = [v + self._y0 for v in self.state["y"].tolist()]
        if self.n_aux:
            values += self.state["y_aux"].tolist()
        return [float(v) for v in values]

    @property
    def y_start(self) -> list[float]:
        """The tracked outputs now (the start, before any step)."""
        return [float(v) + self._y0 for v in self.state["y"].tolist()]

    @property
    def sample(self) -> int:
        return int(self.state["t"][0])

    @property
    def description(self) -> str:
        """One line: the plant served."""
        spec = self.spec
        if not self.vector:
            bounds = f"u in [{self.u_min[0]:g}, {self.u_max[0]:g}]"  # the plant's units
            return f"G(z) = {list(spec.num)} / {list(spec.den)} (dt {spec.period:g}, {bounds})"
        names = self.names
        inputs = ", ".join(
            f"{n} in [{low:g}, {high:g}]"
            for n, low, high in zip(names["u"], self.u_min, self.u_max, strict=True)
        )
        measured = ", ".join(names["y"] + names["y_aux"])
        return (
            f"a {type(spec).__name__} (outputs {measured}; inputs {inputs}; sample {spec.period:g})"
        )

    def step(self, u: Sequence[float]) -> list[float]:
        """One sample with the inputs ``u`` (clipped to the bounds); the measured outputs."""
        import torch

        self.u = [
            min(max(float(v), low), high)
            for v, low, high in zip(u, self.u_min, self.u_max, strict=True)
        ]
        self.state.set("action", torch.tensor([v - self._u0 for v in self.u]))
        self.state = self.env.step(self.state)["next"]
        return self.measured


def _per_input(value: Any, n_u: int) -> list[float]:
    if isinstance(value, int | float):
        return [float(value)] * n_u
    return [float(v) for v in value]


def _per_input(value: Any, n_u: int) -> list[float]:
    if isinstance(value, int | float):
        return [float(value)] * n_u
    return [float(v) for v in value]


def make_served_plant(cfg: DictConfig) -> Plant:
    """The plant ``cfg`` names: a controller's recorded model (``model=``), else the
    plant config's process env."""
    if cfg.model is not None:
        return ModelPlant.from_config(cfg)
    return SimulatedPlant(cfg)


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="plant_server")
def main(cfg: DictConfig) -> None:
    """Hydra entry point of the plant server."""
    from procrl.config import ConfigError

    run(cfg, make_served_plant, (ConfigError, ModelPlantError))


def cli(args: Sequence[str] | None = None) -> None:
    """``python -m procrl.plant_server``: refuses secrets and mistyped keys, then hydra."""
    given = list(sys.argv[1:] if args is None else args)
    check_command_line(PROG, "plant_server", given, overrides=check_overrides)
    main()
