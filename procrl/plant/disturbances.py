"""What acts on the plant besides the controller: one value, from the config to the env."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class Disturbances:
    """Measurement noise, fixed steps on the output and on the input, and random steps.

    Parameters
    ----------
    noise_std : float >= 0
        Std of Gaussian noise on the measured ``y`` [y unit]; 0: off.
    output_step : float
        A step added to the true output from sample ``output_step_time`` on [y unit];
        0: off.
    output_step_time : int >= 0
    input_step : float
        An unmeasured step added to the applied input from the move of sample
        ``input_step_time`` on [u unit] (the observed ``u_last`` stays the actuator's);
        0: off.
    input_step_time : int >= 0
    random_output_step, random_input_step : float >= 0
        Per copy and episode, a step of a size drawn uniformly in ``[-s, s]`` at a sample
        drawn uniformly in the episode, on the output [y unit] or on the applied input
        [u unit]; 0: off.
    load, load_step, load_step_time
        An unmeasured step of ``load_step`` on the parameter ``load`` of an ODE plant's
        right-hand side (e.g. the CSTR's ``feed_temperature`` [K]) from the move of sample
        ``load_step_time`` on; 0: off.
    random_loads : tuple of (str, float)
        Per copy and episode, on each named parameter of an ODE plant's right-hand side
        a step of a size drawn uniformly in ``[-s, s]`` at a sample drawn uniformly in
        the episode (``env.random_loads``: the plant's ``plant.loads``); empty: off.

    The config spells these ``env.noise_std``, ``env.random_*_step`` and
    ``env.random_loads`` for training (:meth:`from_env`: no fixed step), and
    ``protocol.*`` for an evaluation (:attr:`procrl.plant.protocol.Protocol.disturbances`).
    """

    noise_std: float = 0.0
    output_step: float = 0.0
    output_step_time: int = 0
    input_step: float = 0.0
    input_step_time: int = 0
    random_output_step: float = 0.0
    random_input_step: float = 0.0
    load: str | None = None
    load_step: float = 0.0
    load_step_time: int = 0
    random_loads: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        for name in (
            "noise_std",
            "output_step",
            "input_step",
            "random_output_step",
            "random_input_step",
            "load_step",
        ):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not math.isfinite(value)
            ):
                raise ValueError(f"disturbance {name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("noise_std", "random_output_step", "random_input_step"):
            if getattr(self, name) < 0:
                raise ValueError(f"disturbance {name} must be >= 0, got {getattr(self, name)!r}")
        if self.load_step and not (isinstance(self.load, str) and self.load):
            raise ValueError(
                f"a load step of {self.load_step} needs the name of the parameter it steps "
                "(protocol.load, e.g. feed_temperature)"
            )
        loads = tuple((str(name), float(size)) for name, size in self.random_loads)
        for name, size in loads:
            if not (math.isfinite(size) and size > 0):
                raise ValueError(f"a random load step on {name} needs a size > 0, got {size!r}")
        object.__setattr__(self, "random_loads", loads)
        for name in ("output_step_time", "input_step_time", "load_step_time"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"disturbance {name} must be an integer >= 0, got {value!r}")

    @classmethod
    def from_env(cls, env: object, loads: tuple[tuple[str, float], ...] = ()) -> Disturbances:
        """The training episodes' disturbances from the checked ``env`` settings
        (:class:`procrl.config.EnvSettings`); ``loads``: the plant's load steps
        (``plant.loads``), drawn with ``env.random_loads``."""
        if getattr(env, "random_loads", False) and not loads:
            raise ValueError(
                "env.random_loads=true steps the parameters listed in plant.loads, and this "
                "plant lists none: give plant.loads (an ODE plant's {parameter: largest "
                "step}) or set env.random_loads=false"
            )
        return cls(
            noise_std=env.noise_std,
            random_output_step=env.random_output_step,
            random_input_step=env.random_input_step,
            random_loads=tuple(loads) if getattr(env, "random_loads", False) else (),
        )

    @property
    def fixed(self) -> Disturbances:
        """These without the random per-episode steps (what a fixed protocol keeps)."""
        return replace(self, random_output_step=0.0, random_input_step=0.0, random_loads=())

    @property
    def none(self) -> bool:
        """Nothing acts on the plant but the controller (no noise, every step of size 0,
        whatever its sample): every episode is deterministic."""
        sizes = (
            self.output_step,
            self.input_step,
            self.random_output_step,
            self.random_input_step,
            self.load_step,
        )
        return self.noise_std == 0 and not any(sizes) and not self.random_loads


NO_DISTURBANCES = Disturbances()
