"""procrl's plants as Gymnasium environments, for any RL library.

``import procrl.gym`` registers ``procrl/Paper-v0`` (the paper's plant), ``procrl/Column-v0``
(the Wood–Berry column), ``procrl/Reactor-v0`` (the CSTR) and ``procrl/Plant-v0`` (any
plant: ``gymnasium.make("procrl/Plant-v0", plant="<path>.yaml")`` or a procrl plant
option's name). ``pip install "procrl[gym]"`` brings Gymnasium.

Each is procrl's training task for one plant copy, in numpy: the plant of its config
(its nominal model, or one drawn from its ``plant.randomize`` family at every reset with
``randomize=True``) stepped by the runtime's model of it
(:class:`procrl_runtime.model_plant.ModelPlant`: the state space, dead time included,
or the ODE's own RK4), the observation the window the deployed controller builds
(:class:`procrl_runtime.StateWindow`), and the reward of procrl's TorchRL env (eq. 13:
``-(|sp - y| + sqrt(Δuᵀ Q Δu))``, scaled per output and input for several). Numpy
because a TorchRL env of one copy steps in about 650 µs; this one in tens.

Observations (``observation=``)
    ``"window"`` (default): eq. 9, ``(y, sp - y)`` at ``t - d_y … t`` then
    ``u_{t-1} … u_{t-d_a}``, flattened; ``"raw"``: ``(y, setpoint)`` now (and the
    measured outputs without a set-point); ``"internal_model"``: the window of the
    internal-model structure, ``(ŷ, sp - y + z)``, its model and trim moved by the
    applied input as procrl's controller moves them.
Actions
    ``u`` within the plant's input bounds (clipped there), in its units.
Episodes
    ``env.max_steps`` samples (200), truncated, never terminated; a set-point trajectory
    drawn from the config's schedule at each reset (``options={"setpoint": v}`` holds ``v``).
Options of ``make``
    ``overrides``: any procrl config overrides (``["state.d_y=3", "reward=tracking_only"]``);
    ``noise_std``; ``disturbances``: ``{"output_step", "output_step_time", "input_step",
    "input_step_time"}``; ``randomize``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

import procrl.schemas  # noqa: F401  (the typed schemas the plant configs extend)
from procrl.cli import training_config
from procrl.config import build
from procrl.plant.build import (
    make_operating_point,
    make_plant,
    make_randomization,
    make_structure,
    plant_model,
    training_setpoints,
    window_inputs,
)
from procrl.plant.spec import PlantSpec
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl_runtime import StateWindow
from procrl_runtime.model_plant import ModelPlant

OBSERVATIONS = ("window", "raw", "internal_model")
# the registered plants: their option (with the experiment of the same name: its
# set-points, window and structure) and overrides
REGISTERED = {"Paper": ("paper", ()), "Column": ("woodberry", ()), "Reactor": ("cstr", ())}


class ProcessEnv(gymnasium.Env):
    """One copy of a procrl plant with its set-points and reward (module docstring)."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(
        self,
        plant: str = "paper",
        *,
        observation: str = "window",
        overrides: Sequence[str] = (),
        noise_std: float = 0.0,
        disturbances: dict | None = None,
        randomize: bool = False,
    ) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation={observation!r} must be one of {OBSERVATIONS}")
        cfg = training_config(plant, overrides)
        self.spec_plant = make_plant(cfg.plant)
        self.vector = not isinstance(self.spec_plant, PlantSpec)
        point = None if self.vector else make_operating_point(cfg.plant)
        self.setpoints = training_setpoints(build(cfg.setpoint), point)
        self.family = make_randomization(cfg.plant, self.spec_plant) if randomize else None
        self.observation_kind = observation
        self.structure_node = cfg.structure
        self.alpha = np.asarray(list(cfg.reward.alpha), dtype=np.float64)
        self.max_steps = int(cfg.env.max_steps)
        self.d_y = int(cfg.state.d_y)
        self.d_a = window_inputs(cfg.state.d_a, self.spec_plant, None)
        self._plant_kwargs = {"noise_std": float(noise_std), **(disturbances or {})}
        self.names = self._names()
        self.n_y, self.n_u = len(self.names["y"]), len(self.names["u"])
        self.n_aux = len(self.names["y_aux"])
        self.y_scale = _scale(getattr(self.spec_plant, "y_scale", None), self.n_y)
        self.u_scale = _scale(getattr(self.spec_plant, "u_scale", None), self.n_u)
        self.plant = self._model_plant(self.spec_plant)
        low, high = (np.asarray(b, dtype=np.float32) for b in (self.plant.u_min, self.plant.u_max))
        self.action_space = spaces.Box(low, high, dtype=np.float32)
        size = self._observation_size()
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float32)
        self._rng_torch = torch.Generator().manual_seed(0)
        self.observer = Observation(self)

    def _names(self) -> dict[str, list[str]]:
        if not self.vector:
            return {"y": ["y"], "y_aux": [], "u": ["u"]}
        plant = self.spec_plant
        aux = list(getattr(plant, "aux_names", ()))
        return {"y": list(plant.y_names), "y_aux": aux, "u": list(plant.u_names)}

    def _model_plant(self, spec) -> ModelPlant:
        model = plant_model(spec)
        if model is None:
            raise ValueError(
                "this plant has unstable or integrating poles: its Gymnasium environment "
                "steps the runtime's model of it, which needs a stable plant"
            )
        signals = self.names if self.vector else None
        return ModelPlant(model, signals=signals, **self._plant_kwargs)

    def _observation_size(self) -> int:
        features = 2 * self.n_y + self.n_aux
        if self.observation_kind == "raw":
            return features
        return (self.d_y + 1) * features + self.d_a * self.n_u

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rng_torch.manual_seed(int(seed))
        spec = self.spec_plant
        if self.family is not None:
            spec = self.family.sample(self.spec_plant, 1, self._rng_torch)[0]
        self.plant = self._model_plant(spec) if spec is not self.spec_plant else self.plant
        self.plant.seed = int(self.np_random.integers(2**31))
        self.plant.reset()
        held = (options or {}).get("setpoint")
        if held is not None:
            trajectory = np.broadcast_to(np.asarray(held, float), (self.max_steps + 1, self.n_y))
        else:
            drawn = self.setpoints.sample(
                torch.Size([]), self.max_steps + 1, self.n_y, self._rng_torch
            )
            trajectory = drawn.double().numpy()
        self.trajectory = np.array(trajectory, dtype=np.float64)
        self.observer.reset()
        self._u_cost = np.tile(np.asarray(self.plant.u, float), (len(self.alpha) + 1, 1))
        self.t = 0
        return self._observe(), {"setpoint": self.trajectory[0].copy()}

    def _sample(self):
        measured = np.asarray(self.plant.measured, dtype=np.float64)
        y, aux = measured[: self.n_y], measured[self.n_y :]
        setpoint = self.trajectory[self.t]
        if not self.vector:
            return float(y[0]), float(setpoint[0]), None
        return y, setpoint, aux if self.n_aux else None

    def _observe(self) -> np.ndarray:
        y, setpoint, aux = self._sample()
        return self.observer.observe(y=y, setpoint=setpoint, y_aux=aux)

    def step(self, action):
        u = np.clip(np.asarray(action, dtype=np.float64).reshape(self.n_u), *self._bounds())
        self.plant.step(u.tolist())
        self.observer.applied(u)
        reward = self._reward(self.trajectory[self.t], u)
        self.t += 1
        truncated = self.t >= self.max_steps
        return self._observe(), reward, False, truncated, {"setpoint": self.trajectory[self.t]}

    def _bounds(self):
        return np.asarray(self.plant.u_min), np.asarray(self.plant.u_max)

    def _reward(self, setpoint: np.ndarray, u: np.ndarray) -> float:
        """procrl's eq. 13 (``procrl.plant.transforms``): the tracking error of the next
        sample's true output, less the input increments' ``Q``-norm."""
        error = np.abs(setpoint - self.plant.tracked_true) / self.y_scale
        self._u_cost = np.vstack([self._u_cost[1:], u])
        increments = np.diff(self._u_cost, axis=0)[::-1] / self.u_scale
        penalty = math.sqrt(float((self.alpha[:, None] * increments**2).sum()))
        return float(-error.sum() - penalty)


class Observation:
    """What a policy trained on a :class:`ProcessEnv` reads, built from measured samples:
    to run that policy as a controller (``procrl.evaluate controller=…``, or a plant),
    ``reset()`` before an episode, then each sample ``observe(y=…, setpoint=…)`` and, once
    the policy has chosen, ``applied(u)``."""

    def __init__(self, env: ProcessEnv) -> None:
        self.env = env

    def reset(self) -> None:
        env = self.env
        self.model = None
        if env.observation_kind == "internal_model":  # the config's structure, or the default
            self.model = make_structure(env.structure_node, env.spec_plant) or (
                make_internal_model(env.spec_plant, StructureSpec())
            )
            self.model.reset()
        u_start = env.plant.u if env.vector else env.plant.u[0]
        self.window = StateWindow(
            env.d_y + 1, env.d_a, "same", n_features=2 * env.n_y + env.n_aux,
            n_u=env.n_u, u_start=tuple(u_start) if env.vector else u_start,
        )  # fmt: skip
        self.window.reset()
        self._last = None

    def observe(self, *, y, setpoint, y_aux=None) -> np.ndarray:
        """The observation of the sample ``y``, ``setpoint`` (and ``y_aux``)."""
        env = self.env
        self._last = (y, setpoint)
        if env.observation_kind == "raw":
            parts = [np.atleast_1d(y), np.atleast_1d(setpoint)]
            parts += [np.atleast_1d(y_aux)] if y_aux is not None else []
            return np.concatenate(parts).astype(np.float32)
        self.window.push(y=y, setpoint=setpoint, model=self.model, y_aux=y_aux)
        return np.concatenate([self.window.window.ravel(), self.window.u_history.ravel()]).astype(
            np.float32
        )

    def applied(self, u) -> None:
        """The input the plant got after the last observation."""
        env = self.env
        u = np.asarray(u, dtype=np.float64).reshape(env.n_u)
        u = u if env.vector else float(u[0])
        if env.observation_kind != "raw":
            self.window.record(u)
        if self.model is not None:
            y, setpoint = self._last
            self.model.advance(y=y, setpoint=setpoint, u=u)


def _scale(value: Any, n: int) -> np.ndarray:
    return np.ones(n) if value is None else np.broadcast_to(np.asarray(value, float), (n,))


def register() -> None:
    """Register every procrl environment with Gymnasium (done on ``import procrl.gym``)."""
    for name, (plant, overrides) in REGISTERED.items():
        kwargs = {"plant": plant, "overrides": list(overrides)}
        gymnasium.register(f"procrl/{name}-v0", entry_point=ProcessEnv, kwargs=kwargs)
    gymnasium.register("procrl/Plant-v0", entry_point=ProcessEnv)


register()
