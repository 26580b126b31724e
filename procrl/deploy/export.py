"""Export a trained run's controller as ONNX: ``python -m procrl.export run=<run dir>``.

``python -m procrl.export run=<run dir> [out=<file>] [controller=controller.pt]`` writes
the run's shipped controller (``Controller.load(<run dir>/<controller>)``) to ``out``
(default ``<run dir>/controller.onnx``), to be run without torch by
:class:`procrl_runtime.OnnxController`.

The graph is the actor alone, with batch size 1 and no hidden state: ``window
[1, d_y + 1, n_features]`` (the features of each sample, oldest first: ``(y, sp - y)``
for one loop; ``(y_1 … y_n, e_1 … e_n, y_aux …)`` for several) and, when ``d_a > 0``,
``u_history [1, d_a, n_u]`` (oldest first) → ``u [1, n_u]``, all float32. The window
and the input history are the caller's: the file's ``metadata_props`` say how to build
them (``procrl.dims``, ``procrl.window_padding``, the bounds, ``procrl.signals``: the
names of the outputs and inputs of a plant with several, and ``procrl.structure``: the
internal model's matrices and trim, which the runtime steps in numpy beside the graph),
with the procrl version and the source run (see :mod:`procrl_runtime` for the keys).

The exporter is torch's ``torch.export``-based one (``torch.onnx.export(dynamo=True)``,
which needs ``onnxscript``: the ``deploy`` extra). The TorchScript one (``dynamo=False``)
is deprecated in torch 2.13 and cannot export the velocity actor (no ``aten::sinh``).
After writing, the file is checked against the torch actor on random inputs.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import math
import os
import sys
import tempfile
import warnings
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

import procrl
from procrl.baselines.decentralised import recorded_decentralised_pi
from procrl.baselines.pi import recorded_gains
from procrl.cli import check_overrides
from procrl.config import load_run_config
from procrl.files import BEST_FILE, CONF_DIR, CONFIG_FILE
from procrl.plant.build import make_plant, plant_model
from procrl.rl.controller import Controller
from procrl_runtime import (
    FORMAT,
    INPUT_HISTORY,
    INPUT_WINDOW,
    META_CONTROLLER,
    META_DIMS,
    META_FORMAT,
    META_NETWORK,
    META_OPERATING_POINT,
    META_PADDING,
    META_PI,
    META_PLANT,
    META_PLANT_MODEL,
    META_PROCRL,
    META_RUN,
    META_SETPOINT_RANGE,
    META_SHA256,
    META_SIGNALS,
    META_STRUCTURE,
    META_TRAINING,
    META_U_MAX,
    META_U_MIN,
    META_VERSION,
    ONNX_FILE,
    OUTPUT,
    VERSION,
)

PROG = "procrl.export"
# export runs torch's exporter: the deploy extra brings onnx, onnxscript and onnxruntime
EXPORT_HINT = "pip install 'procrl[deploy]' (in a checkout: pip install -e '.[deploy]')"
OPSET = 20
CHECK_SAMPLES = 64  # random (window, history) pairs compared after the export
CHECK_TOLERANCE = 1e-5  # |u_onnx - u_torch| allowed there [actuator spans u_max - u_min]


class ExportError(ValueError):
    """An export request that cannot be carried out (bad run dir, controller, output)."""


def export(
    run: str | Path, out: str | Path | None = None, controller: str = BEST_FILE
) -> tuple[Path, float]:
    """Write ``<run>/<controller>`` as ONNX to ``out`` (default ``<run>/controller.onnx``).

    Returns the file written and the largest ``|u_onnx - u_torch|`` of the check on
    random inputs (NaN when onnxruntime is not installed, so nothing was checked).
    """
    run_dir = Path(run)
    if not run_dir.is_dir():
        raise ExportError(
            f"run={str(run)!r} is not a directory: give the output directory of a procrl.train "
            "run (e.g. run=outputs/2026-12-14/02-30-00)"
        )
    source = run_dir / controller
    if not source.is_file():
        raise ExportError(
            f"controller={controller!r}: no controller file at {source}: give the name of a "
            f"controller file in the run ({BEST_FILE}, or controller_final.pt)"
        )
    try:
        ctrl = Controller.load(source)
    except (FileNotFoundError, ValueError) as error:
        raise ExportError(str(error)) from None
    except RuntimeError as error:  # weights of another shape: load_state_dict's error
        first = str(error).splitlines()[-1].strip() if str(error) else ""
        raise ExportError(
            f"{source} does not fit the networks of this procrl {procrl.__version__} (saved "
            f"by another version?): {first}; export it with the procrl that trained it"
        ) from None
    config = run_dir / CONFIG_FILE
    if ctrl.vector and not (config.is_file() and "plant" in load_run_config(config)):
        raise ExportError(
            f"{source} controls {ctrl.dims.n_u} input(s) from {ctrl.dims.n_features} "
            f"features a sample, and {run_dir} has no {CONFIG_FILE} with its plant to name "
            "them: export a "
            "controller of several loops from its training run's directory"
        )
    target = Path(out) if out is not None else run_dir / ONNX_FILE
    if target.is_dir():
        raise ExportError(
            f"out={str(out)!r} is a directory: give a file, e.g. out={target / ONNX_FILE}"
        )
    try:
        target.parent.mkdir(parents=True, exist_ok=True)  # before the export's seconds
    except OSError as error:
        raise _unwritable(target, error) from None
    program = _export_program(ctrl)
    program.model.metadata_props.update(metadata(ctrl, source))
    return target, _write(ctrl, program, target)


def _unwritable(target: Path, error: OSError) -> ExportError:
    return ExportError(
        f"out={str(target)!r} cannot be written ({error.strerror or error}): give a file "
        "in a folder you can write to"
    )


def metadata(ctrl: Controller, source: Path) -> dict[str, str]:
    """The ``metadata_props`` of the exported file (every value a string).

    From the run directory, when it has them: the training set-point range (its
    ``config.yaml``), the PI tuned at the end of training (``metrics.json``)
    and the plant, so that ``procrl.serve`` needs the ``.onnx`` file alone.
    """
    return {
        **_run_facts(source.parent, ctrl.vector),
        META_FORMAT: FORMAT,
        META_VERSION: str(VERSION),
        META_DIMS: json.dumps(ctrl.dims.as_dict()),
        META_PADDING: ctrl.spec.window_padding,
        META_U_MIN: json.dumps(_numbers(ctrl.dims.u_min)),
        META_U_MAX: json.dumps(_numbers(ctrl.dims.u_max)),
        META_NETWORK: json.dumps(ctrl.spec.as_dict()),
        META_PROCRL: procrl.__version__,
        META_RUN: str(source.parent.resolve()),
        META_CONTROLLER: source.name,
        META_SHA256: hashlib.sha256(source.read_bytes()).hexdigest(),
        META_TRAINING: json.dumps(ctrl.metadata, default=str),
        **({} if ctrl.model is None else {META_STRUCTURE: json.dumps(ctrl.model.as_dict())}),
        **(
            {}
            if ctrl.operating_point is None
            else {META_OPERATING_POINT: json.dumps(ctrl.operating_point.as_dict())}
        ),
    }


def _run_facts(run_dir: Path, vector: bool) -> dict[str, str]:
    facts: dict[str, str] = {}
    config = run_dir / CONFIG_FILE
    if config.is_file():
        run_cfg = load_run_config(config)
        low = OmegaConf.select(run_cfg, "setpoint.low")
        high = OmegaConf.select(run_cfg, "setpoint.high")
        if low is not None and high is not None:
            facts[META_SETPOINT_RANGE] = json.dumps([float(low), float(high)])
        if "plant" in run_cfg:
            facts[META_PLANT] = json.dumps(OmegaConf.to_container(run_cfg.plant, resolve=True))
            model = plant_model(make_plant(run_cfg.plant))
            if model is not None:
                facts[META_PLANT_MODEL] = json.dumps(model)
        if "plant" in run_cfg and vector:  # several loops: the signals' names, their PI
            plant = make_plant(run_cfg.plant)
            facts[META_SIGNALS] = json.dumps(
                {
                    "y": list(plant.y_names),
                    "y_aux": list(getattr(plant, "aux_names", ())),
                    "u": list(plant.u_names),
                }
            )
            pi = recorded_decentralised_pi(run_dir, plant)
            if pi is not None:
                facts[META_PI] = json.dumps(pi.as_dict())
    gains = None if vector else recorded_gains(run_dir)
    if gains is not None:
        facts[META_PI] = json.dumps(gains)
    return facts


def _numbers(value: float | tuple[float, ...]) -> float | list[float]:
    """A bound as the metadata holds it: a number for one input, a list for several."""
    return [float(v) for v in value] if isinstance(value, tuple) else float(value)


def example_inputs(ctrl: Controller) -> tuple[torch.Tensor, ...]:
    """Zeros of the graph's input shapes: the window, and the input history if any."""
    inputs = [torch.zeros(1, ctrl.dims.window, ctrl.dims.n_features)]
    if ctrl.dims.d_a:
        inputs.append(torch.zeros(1, ctrl.dims.d_a, ctrl.dims.n_u))
    return tuple(inputs)


class _Clamped(torch.nn.Module):
    """The actor with the clip of ``Controller.step`` (the velocity actor has its own)."""

    def __init__(self, ctrl: Controller) -> None:
        super().__init__()
        self.actor = ctrl.actor
        self.u_min, self.u_max = ctrl.dims.u_low, ctrl.dims.u_high  # tensors for several

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.actor(*inputs).clamp(self.u_min, self.u_max)


def _translations() -> dict:
    """``aten.sigmoid`` and ``aten.tanh`` as exp-based formulas, not ONNX's Sigmoid and Tanh.

    onnxruntime's CPU Sigmoid and Tanh are fast approximations (absolute errors up to
    1.3e-7 and 2.6e-7, 2 to 8 times torch's): the velocity actor multiplies its sigmoid
    by ``k_max e`` (80 × a few on the paper plant), which made ``u`` differ from torch's by
    up to 4e-5. Through ``exp`` (accurate to float32 rounding in both) the difference is
    an ulp of ``u``. The recurrent cells' own gates are onnxruntime's (LSTM, GRU ops).
    """
    from onnxscript import opset20 as op

    def sigmoid(x):
        one = op.CastLike(1.0, x)
        return op.Div(one, op.Add(one, op.Exp(op.Neg(x))))  # exp(-x) → inf gives 0

    def tanh(x):
        one = op.CastLike(1.0, x)
        decay = op.Exp(op.Mul(op.CastLike(-2.0, x), op.Abs(x)))  # in (0, 1]: no overflow
        return op.Mul(op.Sign(x), op.Div(op.Sub(one, decay), op.Add(one, decay)))

    return {torch.ops.aten.sigmoid.default: sigmoid, torch.ops.aten.tanh.default: tanh}


def _export_program(ctrl: Controller) -> torch.onnx.ONNXProgram:
    names = [INPUT_WINDOW, INPUT_HISTORY][: 1 + bool(ctrl.dims.d_a)]
    try:
        translations = _translations()
    except ImportError:
        raise ExportError(f"exporting needs onnxscript and onnx: {EXPORT_HINT}") from None
    # torch.export and the exporter are chatty (deprecations, missing torchvision ops,
    # progress lines): nothing of it concerns the user of a finished actor
    quiet = logging.getLogger("torch.onnx")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        with (
            warnings.catch_warnings(),
            contextlib.redirect_stdout(io.StringIO()),
            torch.no_grad(),
        ):
            warnings.simplefilter("ignore")
            program = torch.onnx.export(
                _Clamped(ctrl).eval(),
                example_inputs(ctrl),
                dynamo=True,
                input_names=names,
                output_names=[OUTPUT],
                opset_version=OPSET,
                external_data=False,
                custom_translation_table=translations,
                verbose=False,
            )
    finally:
        quiet.setLevel(level)
    return program


def _write(ctrl: Controller, program: torch.onnx.ONNXProgram, target: Path) -> float:
    """Save as one file (weights inside) beside ``target``, check it (:func:`_check`),
    then rename it to ``target``: a failed export or check leaves ``target`` as it was."""
    try:
        handle, temporary = tempfile.mkstemp(
            dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"
        )
        os.close(handle)
    except OSError as error:
        raise _unwritable(target, error) from None
    try:
        program.save(temporary, external_data=False)
        os.chmod(temporary, 0o644)
        worst = _check(ctrl, Path(temporary))
        os.replace(temporary, target)
    except OSError as error:
        Path(temporary).unlink(missing_ok=True)
        raise _unwritable(target, error) from None
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return worst


def _check(ctrl: Controller, path: Path) -> float:
    """Largest ``|u_onnx - u_torch|`` on random windows and histories (an error beyond
    :data:`CHECK_TOLERANCE` actuator spans); NaN without onnxruntime."""
    try:
        from procrl_runtime import OnnxController

        session = OnnxController.load(path).session
    except ImportError:
        return float("nan")
    generator = torch.Generator().manual_seed(0)
    dims = ctrl.dims
    draw = _vector_inputs if ctrl.vector else _siso_inputs
    worst = 0.0
    for _ in range(CHECK_SAMPLES):
        inputs = draw(dims, generator)
        with torch.no_grad():
            expected = ctrl.actor(*inputs).clamp(dims.u_low, dims.u_high)
        feeds = {n: t.numpy() for n, t in zip((INPUT_WINDOW, INPUT_HISTORY), inputs, strict=False)}
        (got,) = session.run([OUTPUT], feeds)
        worst = max(worst, float(abs(got.reshape(-1) - expected.reshape(-1).numpy()).max()))
    span = np.asarray(dims.u_max, dtype=float) - np.asarray(dims.u_min, dtype=float)
    tolerance = CHECK_TOLERANCE * float(np.min(span))
    if not worst <= tolerance:
        raise RuntimeError(
            f"the exported graph disagrees with the torch actor by up to {worst:.3g} "
            f"(tolerance {tolerance:.3g}) on random inputs: not written. Please report it "
            f"with torch {torch.__version__} and the run's network config"
        )
    return worst


def _siso_inputs(dims, generator: torch.Generator) -> list[torch.Tensor]:
    """A random window of ``(y, sp - y)`` (outputs around the set-points) and inputs;
    with the mismatch channel a third feature of the same size."""
    y = 5 * dims.y_scale * torch.rand(1, dims.window, 1, generator=generator) - dims.y_scale
    sp = dims.y_scale * torch.rand(1, 1, 1, generator=generator)
    extra = dims.n_features - 2
    mismatch = dims.y_scale * (2 * torch.rand(1, dims.window, extra, generator=generator) - 1)
    inputs = [torch.cat([y, sp - y, mismatch], dim=-1)]
    if dims.d_a:
        span = dims.u_max - dims.u_min
        inputs.append(dims.u_min + span * torch.rand(1, dims.d_a, 1, generator=generator))
    return inputs


def _vector_inputs(dims, generator: torch.Generator) -> list[torch.Tensor]:
    """Random features within their normalisation around its offset, and inputs
    inside their bounds."""
    scale = torch.as_tensor(dims.y_scale, dtype=torch.float32)
    offset = torch.as_tensor(dims.y_offset, dtype=torch.float32)
    unit = 2 * torch.rand(1, dims.window, dims.n_features, generator=generator) - 1
    inputs = [offset + scale * unit]
    if dims.d_a:
        low, high = dims.u_low, dims.u_high
        drawn = torch.rand(1, dims.d_a, dims.n_u, generator=generator)
        inputs.append(low + (high - low) * drawn)
    return inputs


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="export")
def main(cfg: DictConfig) -> None:
    """Hydra entry point: writes the file, or exits 2 with one line naming the problem."""
    try:
        if OmegaConf.is_missing(cfg, "run"):
            raise ExportError(
                f"run=<run dir> is required: python -m {PROG} run=outputs/<date>/<time>"
            )
        path, worst = export(str(cfg.run), cfg.out, str(cfg.controller))
    except ExportError as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        sys.exit(2)
    checked = "" if math.isnan(worst) else f" (checked: max |u_onnx - u_torch| {worst:.2g})"
    print(f"written: {path}{checked}")


def cli() -> None:
    """``python -m procrl.export``: procrl's own message for a mistyped key, then hydra."""
    check_overrides(PROG, "export", sys.argv[1:])
    main()
