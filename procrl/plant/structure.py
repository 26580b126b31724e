"""The internal-model (IMC) structure that makes any actor offset-free, batched for the env.

Beside each plant copy runs the nominal model of the plant the run trains on, fed the
applied (clipped) input: ``x̂_{t+1} = A x̂_t + B u_t``, ``ŷ_t = C x̂_t (+ D u_{t-1})``.
The actor's window holds ``(ŷ_t, ê_t)`` instead of ``(y_t, sp_t - y_t)``, with
``ê_t = sp_t - y_t + z_t``, where the trim ``z`` integrates a saturated error,

    ``z_{t+1} = z_t + k_z · clip(sp_t - y_t, -b, b)``,

frozen while ``u_t`` sits at a bound and the error pushes further (anti-windup). With
``predict`` the window holds the model's output over its dead time, ``ŷ(t + h | t)``,
and the error against it instead (the Smith predictor's; :func:`procrl_runtime.prediction`).

Why it is offset-free: at a rest point of the loop with the input inside its bounds,
``z`` is constant, so ``clip(sp - y) = 0``, i.e. ``sp = y`` exactly, whatever the actor's
weights and whatever the (stable) plant. On the nominal plant without disturbance
``ŷ = y`` and ``z`` stays near zero, so the actor meets the world it was trained in;
on a drifted plant or under a disturbance the trim moves ``ê`` until the actor's rest
input is the one the plant needs. The band ``b`` keeps the trim from winding up during
transients (an unsaturated trim integrates every set-point step).

:class:`procrl_runtime.InternalModel` is the same structure for one loop in numpy (the
controller files and the torch-free runtime); :class:`InternalModelTransform` is the
batched torch form the env steps. ``tests/test_structure.py`` holds one against the other.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, replace

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from procrl.plant.spec import PlantSpec
from procrl_runtime import (
    BOUND_TOLERANCE,
    InternalModel,
    MultiLoopModel,
    ODEModel,
    function_path,
    import_function,
    mismatch_smoothing,
    rk4,
)

STRUCTURES = ("internal_model", "none")
MODELS = ("linearised", "nonlinear")  # an ODE plant's internal model
Y_MODEL_KEY, TRIM_KEY, X_MODEL_KEY, MISMATCH_KEY = "y_model", "trim", "x_model", "mismatch"
PREVIOUS_KEY = "y_setpoint_last"  # (y_{t-1}, sp_{t-1}) for the resting trim


@dataclass(frozen=True)
class StructureSpec:
    """What surrounds the actor (the ``structure`` config group), checked on creation.

    Parameters
    ----------
    kind : {"internal_model", "none"}
        The internal model and trim around the actor, or the actor alone (the paper's).
    trim_gain : float >= 0
        ``k_z``: the trim's integral gain per sample (0: no trim, the model alone).
    trim_band : float > 0
        ``b``: the tracking error is clipped to ``[-b, b]`` before it is integrated
        [y unit]; small, so the trim removes offsets without winding up in transients.
    mismatch_filter : float >= 0
        ``τ``: the plant-model mismatch ``y - ŷ`` reaches the actor through a first-order
        low-pass of ``τ`` samples (the classical IMC filter: less gain on what the model
        gets wrong, slower disturbance rejection); 0: unfiltered, ``ê = sp - y + z``.
        The filter of the shipped controller and of the evaluations that choose it.
    training_mismatch_filter : float >= 0 or None
        The filter of the training env alone (None: ``mismatch_filter``): an actor
        trained on the unfiltered mismatch and shipped with a filter keeps its response
        to set-points and steps and passes less of the sensor's noise on to ``u``.
    training_trim_band : float > 0 or None
        The trim's band in the training env alone (None: ``trim_band``): an actor trained
        inside a narrow trim, which winds up little in the transients it learns from,
        and shipped inside a wider one that removes an offset faster.
    mismatch_channel : bool
        The actor's window also holds the plant-model mismatch ``y - ŷ`` as its own
        feature, ``(ŷ, ê, y - ŷ)`` a sample, so that it can tell a model error from a
        set-point step (one loop only).
    trim_rest_gain : float >= 0
        ``k_r``: while the loop rests (the measured ``y`` moved at most ``trim_band``
        since the last sample and the set-point held) the trim also integrates the whole
        error, ``z += k_r (sp - y)``, so a sustained offset goes at that rate instead of
        the band's ``k_z b`` (one loop only); 0: off.
    predict : bool
        The actor sees the model's output over its dead time, ``ŷ(t + h | t)`` from the
        inputs already applied, and the error against it (the Smith predictor's
        feedback) instead of the output now; ``h`` is each output's dead time in the
        model (:func:`procrl_runtime.prediction`).
    """

    kind: str = "internal_model"
    trim_gain: float = 0.05
    trim_band: float = 0.02
    mismatch_filter: float = 0.0
    training_mismatch_filter: float | None = None
    training_trim_band: float | None = None
    mismatch_channel: bool = False
    trim_rest_gain: float = 0.0
    model: str = "linearised"
    model_aux: bool = False
    predict: bool = False

    def __post_init__(self) -> None:
        if self.kind not in STRUCTURES:
            raise ValueError(
                f"structure.kind must be one of {', '.join(STRUCTURES)}, got {self.kind!r}"
            )
        checks = (
            ("trim_gain", False),
            ("trim_band", True),
            ("mismatch_filter", False),
            ("trim_rest_gain", False),
        )
        for name, strict in checks:
            value = getattr(self, name)
            number = isinstance(value, int | float) and not isinstance(value, bool)
            positive = number and math.isfinite(value) and value > 0
            if not (positive or (number and not strict and value == 0)):
                bound = "> 0" if strict else ">= 0"
                raise ValueError(f"structure.{name} must be a finite number {bound}, got {value!r}")
        if self.model not in MODELS:
            raise ValueError(
                f"structure.model must be one of {', '.join(MODELS)}, got {self.model!r}"
            )
        if not isinstance(self.model_aux, bool):
            raise ValueError(f"structure.model_aux must be true or false, got {self.model_aux!r}")
        if self.model_aux and self.model != "nonlinear":
            raise ValueError(
                "structure.model_aux=true gives the actor the nonlinear model's states: "
                "set structure.model=nonlinear too"
            )
        if not isinstance(self.predict, bool):
            raise ValueError(f"structure.predict must be true or false, got {self.predict!r}")
        if not isinstance(self.mismatch_channel, bool):
            raise ValueError(
                f"structure.mismatch_channel must be true or false, got {self.mismatch_channel!r}"
            )
        for name, strict in (("training_mismatch_filter", False), ("training_trim_band", True)):
            value = getattr(self, name)  # the training env's own, or None: the shipped one
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if value is not None and not (
                number and math.isfinite(value) and (value > 0 or (not strict and value == 0))
            ):
                bound = "> 0" if strict else ">= 0"
                raise ValueError(
                    f"structure.{name} must be a finite number {bound} or null, got {value!r}"
                )

    def for_training(self) -> StructureSpec:
        """The structure the training env runs (``training_mismatch_filter`` and
        ``training_trim_band`` applied)."""
        changes = {}
        if self.training_mismatch_filter is not None:
            changes["mismatch_filter"] = self.training_mismatch_filter
        if self.training_trim_band is not None:
            changes["trim_band"] = self.training_trim_band
        return replace(self, **changes) if changes else self

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def make_internal_model(
    plant: PlantSpec, spec: StructureSpec | None
) -> InternalModel | MultiLoopModel | None:
    """The internal model of ``plant`` (its nominal state space) with ``spec``'s trim,
    or None for ``structure.kind=none``. Refuses a model that is not stable.

    A transfer-function matrix gets its own state space, an ODE plant its linearisation
    at the start (the steady state of ``u0``), both as a :class:`MultiLoopModel` with
    output ``i`` paired with input ``i``."""
    if spec is None or spec.kind == "none":
        return None
    if spec.model == "nonlinear" and not hasattr(plant, "rhs"):
        raise ValueError(
            f"structure.model=nonlinear runs an ODE plant's right-hand side beside it; this "
            f"plant ({type(plant).__name__}) is linear: set structure.model=linearised"
        )
    if not isinstance(plant, PlantSpec):
        for name, value in (("mismatch_channel", "false"), ("trim_rest_gain", "0")):
            if getattr(spec, name):
                raise ValueError(
                    f"structure.{name} is for one loop; this plant has several "
                    f"({type(plant).__name__}): set structure.{name}={value}"
                )
        return _multi_loop_model(plant, spec)
    radius = plant.spectral_radius
    if not radius < 1.0:
        raise ValueError(
            f"structure=internal_model runs the plant's model beside it, which needs a stable "
            f"model: plant.den has a pole of modulus {radius:.4g} (>= 1). Use structure=none "
            "for an unstable or integrating plant"
        )
    gain = plant.steady_state_gain
    if not (math.isfinite(gain) and gain != 0):
        raise ValueError(
            f"structure=internal_model needs a plant with a non-zero static gain, got {gain:.4g}"
        )
    a, b, c, d = plant.state_space()
    return InternalModel(
        a=a,
        b=b,
        c=c,
        d=d,
        trim_gain=spec.trim_gain,
        trim_band=spec.trim_band,
        u_min=plant.u_min,
        u_max=plant.u_max,
        direction=1.0 if gain > 0 else -1.0,
        mismatch_filter=spec.mismatch_filter,
        mismatch_channel=spec.mismatch_channel,
        trim_rest_gain=spec.trim_rest_gain,
        predict=spec.predict,
    )


def _multi_loop_model(plant, spec: StructureSpec) -> MultiLoopModel:
    """The :class:`MultiLoopModel` of a transfer-function matrix or an ODE plant (an
    :class:`ODEModel` with ``structure.model=nonlinear``; the direction of each loop is
    its linearisation's at the start)."""
    if hasattr(plant, "linearised"):  # an ODE: its linearisation at the start
        linear = plant.linearised()
        a, b, c, d = (np.asarray(m, dtype=float) for m in (linear.A, linear.B, linear.C, linear.D))
        y_ref, u_ref = list(plant.y_start), list(plant.u0)
    else:
        a, b, c, d = plant.state_space()
        y_ref, u_ref = [0.0] * plant.n_y, [0.0] * plant.n_u
    radius = float(np.max(np.abs(np.linalg.eigvals(a))))
    if not radius < 1.0:
        raise ValueError(
            f"structure=internal_model runs the plant's model beside it, which needs a "
            f"stable model: it has a pole of modulus {radius:.4g}; use structure=none"
        )
    if plant.n_y > plant.n_u:
        raise ValueError(
            f"structure=internal_model pairs every output with an input; this plant has "
            f"{plant.n_y} outputs and {plant.n_u} inputs: use structure=none"
        )
    pairs = [(i, i) for i in range(plant.n_y)]
    gain = c @ np.linalg.solve(np.eye(a.shape[0]) - a, b) + d
    direction = [1.0 if gain[i, j] > 0 else -1.0 for i, j in pairs]
    if any(gain[i, j] == 0 for i, j in pairs):
        raise ValueError(f"structure=internal_model: a paired channel has no static gain ({gain})")
    loops = dict(  # the trims and their anti-windup, whichever model runs beside
        trim_gain=spec.trim_gain,
        trim_band=spec.trim_band,
        u_min=list(plant.u_min),
        u_max=list(plant.u_max),
        pairs=pairs,
        direction=direction,
        y_scale=list(plant.y_scale),
        u_ref=u_ref,
        mismatch_filter=spec.mismatch_filter,
        predict=spec.predict,
    )
    if spec.model == "nonlinear":
        return _ode_model(plant, spec, loops)
    return MultiLoopModel(a=a, b=b, c=c, d=d, y_ref=y_ref, **loops)


def _ode_model(plant, spec: StructureSpec, loops: dict) -> ODEModel:
    """The :class:`ODEModel` of an ODE plant, its right-hand side checked to be
    importable by name and to give on numpy arrays what it gives on torch tensors."""
    rhs = plant.rhs
    function = rhs.func if isinstance(rhs, functools.partial) else rhs
    path = function_path(function)
    try:
        imported = import_function(path)
    except ValueError:
        imported = None
    if imported is not function:
        raise ValueError(
            f"structure.model=nonlinear records plant.rhs by name, and {path!r} does not "
            "import back as the same function: define it at the top level of an "
            "importable module"
        )
    parameters = {k: float(v) for k, v in plant.parameters.items()}
    model = ODEModel(
        rhs=path,
        parameters=parameters,
        x_start=list(plant.x_start),
        tracked=[plant.states.index(name) for name in plant.tracked],
        sample_time=plant.sample_time,
        substeps=plant.substeps,
        aux=[plant.states.index(name) for name in plant.aux_names],
        model_aux=spec.model_aux,
        **loops,
    )
    x, u = np.asarray(plant.x_start, float), np.asarray(plant.u0, float)
    try:
        on_numpy = np.asarray(function(x[None], u[None], **parameters), dtype=float)
    except Exception as error:  # any failure means: not written for numpy arrays
        on_numpy = error
    on_torch = plant.derivative(x, u)
    if isinstance(on_numpy, Exception) or not np.allclose(
        on_numpy.reshape(-1), on_torch, rtol=1e-9, atol=1e-12
    ):
        raise ValueError(
            f"structure.model=nonlinear runs plant.rhs ({path}) on numpy arrays in the "
            f"controller's runtime, and on numpy it gives {on_numpy!r} where torch gives "
            f"{on_torch.tolist()}: write it with the array's own library, as "
            "procrl.plant.cstr does, or set structure.model=linearised"
        )
    return model


class InternalModelTransform(Transform):
    """The internal model and trim of every plant copy, stepped in one batched product;
    writes the ``(ŷ_t, ê_t)`` tuple the window stacks (``ye``, ``[*B, 1, 2]``).

    Keys it adds to the observation (each copy's own, carried from step to step):
    With the mismatch channel the tuple is ``(ŷ_t, ê_t, y_t - ŷ_t)`` (``[*B, 1, 3]``).
    ``x_model`` ``[*B, n_x]`` (the model's state ``x̂_t``), ``y_model`` ``[*B, 1]``
    (``ŷ_t``), ``trim`` ``[*B, 1]`` (``z_t``). It reads ``y``, ``setpoint`` and the
    applied input ``u_last`` of the plant. With an :class:`ODEModel` ``x_model`` is the
    model's process state, stepped by the plant's right-hand side and RK4 over the batch.
    No TorchRL transform runs a model beside the env, hence this one.
    """

    def __init__(
        self, model: InternalModel, *, out_key: str = "ye", aux_key: str | None = None
    ) -> None:
        super().__init__(
            in_keys=["y", "setpoint", "u_last"],
            out_keys=[out_key, Y_MODEL_KEY, TRIM_KEY, X_MODEL_KEY, MISMATCH_KEY],
        )
        self.aux_key = aux_key  # measured outputs without a set-point, after (ŷ, ê)
        for name in ("a", "b", "c", "d"):  # transposed: rows of copies step as x @ A^T
            matrix = torch.as_tensor(getattr(model, name).T, dtype=torch.float32)
            self.register_buffer(f"_{name}_t", matrix.contiguous())
        # the prediction over the dead time, ŷ(t+h|t) = P x̂ + Q u (runtime.prediction)
        self.predict = bool(getattr(model, "predict", False)) and not isinstance(model, ODEModel)
        p, q = model._prediction
        for name, matrix in (("p", p), ("q", q)):
            matrix = torch.as_tensor(np.atleast_2d(matrix).T, dtype=torch.float32)
            self.register_buffer(f"_{name}_t", matrix.contiguous())
        self.n_x, self.n_y = model.a.shape[0], model.c.shape[0]
        self.trim_gain, self.trim_band = model.trim_gain, model.trim_band
        self.u_min, self.u_max, self.direction = model.u_min, model.u_max, model.direction
        self.tolerance = BOUND_TOLERANCE * (model.u_max - model.u_min)
        self.filtered = model.mismatch_filter > 0
        self.channel = bool(getattr(model, "mismatch_channel", False))
        self.rest_gain = float(getattr(model, "trim_rest_gain", 0.0))
        if self.rest_gain:
            self.out_keys = [*self.out_keys, PREVIOUS_KEY]
        self.smoothing = mismatch_smoothing(model.mismatch_filter)
        # several loops, or a model around an operating point: one constant per output
        # and input, as float32 tensors (the SISO model keeps its plain numbers)
        self.multi = isinstance(model, MultiLoopModel)
        self.ode = isinstance(model, ODEModel)
        if self.ode:  # the right-hand side steps the batch, as the plant's RK4 does
            self.rhs = functools.partial(import_function(model.rhs), **model.parameters)
            self.sample_time, self.substeps = model.sample_time, model.substeps
            self.register_buffer("_x_start", torch.as_tensor(model.x_start, dtype=torch.float32))
            self.tracked = torch.as_tensor(model.tracked)
            self.model_aux = torch.as_tensor(model.aux) if model.model_aux else None
        if self.multi:
            paired = model.paired_input
            as_tensor = lambda v: torch.as_tensor(np.asarray(v), dtype=torch.float32)  # noqa: E731
            self.paired = torch.as_tensor(paired)
            self.u_min, self.u_max = as_tensor(model.u_min[paired]), as_tensor(model.u_max[paired])
            self.tolerance = as_tensor(model._tolerance[paired])
            self.direction = as_tensor(model.direction)
            self.trim_band = as_tensor(model.trim_band * model.y_scale)
            self.y_ref, self.u_ref = as_tensor(model.y_ref), as_tensor(model.u_ref)

    def _features(
        self, td: TensorDictBase, y_model: torch.Tensor, trim: torch.Tensor, mismatch: torch.Tensor
    ) -> None:
        """``ye`` from ``ŷ_t``, ``z_t`` and the filtered mismatch before this sample ``m_{t-1}``
        (with the prediction: ``ŷ(t+h|t)`` and the error against it)."""
        y = td.get("y")
        if self.filtered:
            mismatch = mismatch + self.smoothing * (y - y_model - mismatch)
            error = td.get("setpoint") - y_model - mismatch + trim
        else:
            error = td.get("setpoint") - y + trim
        shown = y_model
        if self.predict:
            shown = self._y_predicted(td.get(X_MODEL_KEY), td.get("u_last"))
            error = error - (shown - y_model)
        parts = [shown, error] + ([y - y_model] if self.channel else [])
        if self.aux_key and self.ode and self.model_aux is not None:
            parts += [td.get(X_MODEL_KEY)[..., self.model_aux]]  # the model's y_aux
        elif self.aux_key:
            parts += [td.get(self.aux_key)]
        td.set(self.out_keys[0], torch.cat(parts, dim=-1).unsqueeze(-2))
        td.set(Y_MODEL_KEY, y_model)
        td.set(TRIM_KEY, trim)
        td.set(MISMATCH_KEY, mismatch)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        # every copy from rest; TorchRL keeps the old values of copies not being reset
        u = tensordict_reset.get("u_last")
        if self.ode:
            x = self._x_start.expand(*u.shape[:-1], self.n_x).clone()
        else:
            x = u.new_zeros(*u.shape[:-1], self.n_x)
        tensordict_reset.set(X_MODEL_KEY, x)
        y_model = self._y_model(x, u)
        zeros = torch.zeros_like(y_model)
        self._features(tensordict_reset, y_model, zeros, zeros)
        if self.rest_gain:  # no last sample yet: never resting at the first
            nan = torch.full_like(y_model, float("nan"))
            tensordict_reset.set(PREVIOUS_KEY, torch.cat([nan, nan], -1))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        u = next_tensordict.get("u_last")  # u_t as applied (clipped)
        error = tensordict.get("setpoint") - tensordict.get("y")  # sp_t - y_t, measured
        trim = tensordict.get(TRIM_KEY)
        paired = u[..., self.paired] if self.multi else u  # the input of each output's loop
        pushing = ((paired >= self.u_max - self.tolerance) & (self.direction * error > 0)) | (
            (paired <= self.u_min + self.tolerance) & (self.direction * error < 0)
        )
        band = self.trim_band
        increment = self.trim_gain * (
            error.clamp(-band, band)
            if not self.multi
            else torch.maximum(torch.minimum(error, band), -band)
        )
        if self.rest_gain:
            y, setpoint = tensordict.get("y"), tensordict.get("setpoint")
            last = tensordict.get(PREVIOUS_KEY)
            resting = ((y - last[..., :1]).abs() <= band) & (setpoint == last[..., 1:])
            increment = increment + torch.where(resting, self.rest_gain * error, 0.0)
            next_tensordict.set(PREVIOUS_KEY, torch.cat([y, setpoint], -1))
        trim = torch.where(pushing, trim, trim + increment)
        if self.ode:
            x = rk4(self.rhs, tensordict.get(X_MODEL_KEY), u, self.sample_time, self.substeps)
        else:
            u_model = u - self.u_ref if self.multi else u
            x = tensordict.get(X_MODEL_KEY) @ self._a_t + u_model @ self._b_t
        next_tensordict.set(X_MODEL_KEY, x)
        mismatch = tensordict.get(MISMATCH_KEY)
        self._features(next_tensordict, self._y_model(x, u), trim, mismatch)
        return next_tensordict

    def _y_model(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``ŷ = C x̂ + D u`` (around the operating point for a :class:`MultiLoopModel`)."""
        if self.ode:
            return x[..., self.tracked]
        if not self.multi:
            return x @ self._c_t + u @ self._d_t
        return self.y_ref + x @ self._c_t + (u - self.u_ref) @ self._d_t

    def _y_predicted(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``ŷ(t + h | t) = P x̂ + Q u_{t-1}`` (around the operating point for several loops)."""
        if not self.multi:
            return x @ self._p_t + u @ self._q_t
        return self.y_ref + x @ self._p_t + (u - self.u_ref) @ self._q_t

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict  # everything happens in _step and _reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        y_spec = observation_spec["y"]
        batch, n_y = y_spec.shape[:-1], self.n_y
        features = (3 if self.channel else 2) * n_y
        if self.aux_key:
            features += observation_spec[self.aux_key].shape[-1]
        observation_spec[self.out_keys[0]] = Unbounded((*batch, 1, features), dtype=y_spec.dtype)
        observation_spec[Y_MODEL_KEY] = Unbounded((*batch, n_y), dtype=y_spec.dtype)
        observation_spec[TRIM_KEY] = Unbounded((*batch, n_y), dtype=y_spec.dtype)
        observation_spec[X_MODEL_KEY] = Unbounded((*batch, self.n_x), dtype=y_spec.dtype)
        observation_spec[MISMATCH_KEY] = Unbounded((*batch, n_y), dtype=y_spec.dtype)
        if self.rest_gain:
            observation_spec[PREVIOUS_KEY] = Unbounded((*batch, 2), dtype=y_spec.dtype)
        return observation_spec
