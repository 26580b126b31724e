"""What ``procrl.export`` writes into a controller's ONNX file and the runtime reads:
the metadata keys, the graph's names, and the check of both."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

# What procrl.export writes and this module reads (kept here: procrl.files imports torch).
ONNX_FILE = "controller.onnx"  # the exported controller in a run directory
FORMAT = "procrl.onnx_controller"
# 4: the plant's units (procrl.operating_point); 3: several outputs and inputs
# (procrl.signals); 2 adds procrl.structure
VERSION = 4
READS = ("1", "2", "3", "4")
INPUT_WINDOW, INPUT_HISTORY, OUTPUT = "window", "u_history", "u"
PADDINGS = ("rest", "same")
# metadata_props of the ONNX model: every value a string (JSON where not plain text)
META_FORMAT = "procrl.format"
META_VERSION = "procrl.format_version"
META_DIMS = "procrl.dims"  # procrl.rl.networks.Dims as JSON
META_PADDING = "procrl.window_padding"  # "rest" or "same"
META_U_MIN, META_U_MAX = "procrl.u_min", "procrl.u_max"  # JSON numbers
META_NETWORK = "procrl.network"  # procrl.rl.networks.NetworkSpec as JSON (for the record)
META_PROCRL = "procrl.version"  # the procrl that exported it
META_RUN = "procrl.source_run"  # the run directory it came from
META_CONTROLLER = "procrl.source_controller"  # the controller file's name in it
META_SHA256 = "procrl.source_sha256"  # of that controller file
META_TRAINING = "procrl.training"  # the controller file's metadata (frames, returns)
META_SETPOINT_RANGE = "procrl.setpoint_range"  # JSON [low, high] of the training set-points
META_PI = "procrl.pi"  # JSON {"kp", "ki"}: the PI tuned on the training plant
META_PLANT = "procrl.plant"  # JSON of the run's plant config (for the record)
META_PLANT_MODEL = "procrl.plant_model"  # JSON of the nominal plant's model (model_plant)
META_STRUCTURE = "procrl.structure"  # JSON of the internal model's as_dict(), absent: none
META_SIGNALS = "procrl.signals"  # JSON {"y", "y_aux", "u"}: the plant's names (several loops)
# JSON of OperatingPoint.as_dict(): the plant's units the controller speaks; absent: deviations
META_OPERATING_POINT = "procrl.operating_point"
INSTALL_HINT = "pip install numpy onnxruntime==1.32.0 (procrl-runtime's dependencies)"


def _json(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _check(path: Path, metadata: dict[str, str], session: Any) -> tuple[dict[str, Any], str]:
    """The dims and padding the file's metadata gives, checked against its graph."""
    if metadata.get(META_FORMAT) != FORMAT:
        raise ValueError(
            f"{path} is an ONNX model but not a procrl controller (no '{META_FORMAT}: "
            f"{FORMAT}' metadata): export a run with python -m procrl.export run=<run dir>"
        )
    if metadata.get(META_VERSION) not in READS:
        raise ValueError(
            f"{path} has procrl ONNX format version {metadata.get(META_VERSION)}; this "
            f"procrl reads versions {', '.join(READS)}: export the run again with this procrl"
        )
    try:
        dims = json.loads(metadata[META_DIMS])
        padding = metadata[META_PADDING]
        window, d_a = int(dims["window"]), int(dims["d_a"])
        n_features, n_u = int(dims.get("n_features", 2)), int(dims.get("n_u", 1))
        u_min = np.broadcast_to(np.asarray(dims["u_min"], dtype=float), (n_u,))
        u_max = np.broadcast_to(np.asarray(dims["u_max"], dtype=float), (n_u,))
        signals = _json(metadata.get(META_SIGNALS))
        channels = model_features(_json(metadata.get(META_STRUCTURE)))
        if signals is not None:
            n_y, n_aux = len(signals["y"]), len(signals["y_aux"])
            names_fit = len(signals["u"]) == n_u and 2 * n_y + n_aux == n_features
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(
            f"{path} has broken procrl metadata ({type(error).__name__}: {error}): "
            "export the run again"
        ) from None
    if padding not in PADDINGS:
        raise ValueError(
            f"{path} has {META_PADDING}={padding!r}; this procrl knows {', '.join(PADDINGS)}"
        )
    vector = n_u > 1 or n_features - channels > 2
    if window < 1 or d_a < 0 or n_u < 1 or n_features < 2 or (vector and signals is None):
        raise ValueError(
            f"{path} holds no controller this procrl steps (dims {dims}"
            + (", no procrl.signals" if vector and signals is None else "")
            + "): export the run again"
        )
    if signals is not None and not names_fit:
        raise ValueError(
            f"{path}: its {META_SIGNALS} {signals} do not fit its dims ({n_features} "
            f"features a sample, {n_u} inputs): export the run again"
        )
    if not np.all(u_min < u_max):
        raise ValueError(
            f"{path} has input bounds u_min={u_min.tolist()} not below u_max={u_max.tolist()}"
        )
    expected = {INPUT_WINDOW: [1, window, n_features]}
    if d_a:
        expected[INPUT_HISTORY] = [1, d_a, n_u]
    graph = {i.name: list(i.shape) for i in session.get_inputs()}
    outputs = {o.name: list(o.shape) for o in session.get_outputs()}
    if graph != expected or outputs != {OUTPUT: [1, n_u]}:
        raise ValueError(
            f"{path}: the graph's inputs {graph} and outputs {outputs} are not what its "
            f"metadata says ({expected} → {{'{OUTPUT}': [1, {n_u}]}}): export the run again"
        )
    return dims, padding


def model_features(model: Any) -> int:
    """Features per sample the internal model adds beyond ``(ŷ, ê)`` per output: 1 with
    the mismatch channel (a model, or its recorded dict), else 0."""
    if isinstance(model, dict):
        return int(bool(model.get("mismatch_channel", False)))
    return int(bool(getattr(model, "mismatch_channel", False)))
