"""procrl's runtime: an exported controller (``python -m procrl.export``) run with
onnxruntime and numpy, without torch, and the OPC UA loop around it.

:class:`OnnxController` (``load``, ``reset``, ``step``) rebuilds the window, the input
history and the internal model that training built for the actor from the ONNX file's
metadata, so it returns the inputs procrl's torch controller returns (to float32
rounding) for the same measurements, in the plant's units where the plant has them.
Beside the internal model, :class:`DriftMonitor` tells whether the model still
matches the plant. The PIs (:class:`PIController`, :class:`DecentralisedPI`) are the
loop's fallback.

The commands: ``procrl-serve`` (:mod:`procrl_runtime.serve`, the loop over OPC UA),
``procrl-plant-server`` (:mod:`procrl_runtime.plant_server`, a plant a controller
records, served for a bench) and ``procrl-certificate``.

Examples
--------
>>> from procrl_runtime import OnnxController
>>> ctrl = OnnxController.load("outputs/<run>")  # doctest: +SKIP
>>> ctrl.reset()                                  # doctest: +SKIP
>>> u = ctrl.step(y=0.0, setpoint=3.0)            # doctest: +SKIP
"""

from __future__ import annotations

__version__ = "0.19.0"

from procrl_runtime.controller import (
    TRACKING_SAMPLES,
    OnnxController,
)
from procrl_runtime.drift import (
    DRIFT_AGREEMENT,
    DRIFT_GAIN_TOLERANCE,
    DRIFT_MAD_TO_STD,
    DRIFT_NOISE_SAMPLES,
    DRIFT_SETTLED,
    DRIFT_SIGNIFICANCE,
    DRIFT_WINDOW,
    DriftMonitor,
    monitor_for,
    settling_samples,
)
from procrl_runtime.linear_model import (
    BOUND_TOLERANCE,
    InternalModel,
    mismatch_smoothing,
    prediction,
)
from procrl_runtime.metadata import (
    FORMAT,
    INPUT_HISTORY,
    INPUT_WINDOW,
    INSTALL_HINT,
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
    PADDINGS,
    READS,
    VERSION,
    model_features,
)
from procrl_runtime.models import (
    model_from_dict,
)
from procrl_runtime.multi_loop import (
    MultiLoopModel,
)
from procrl_runtime.ode_model import (
    ODEModel,
    function_path,
    import_function,
    rk4,
)
from procrl_runtime.operating_point import (
    OperatingPoint,
    operating_point_of,
)
from procrl_runtime.pi import (
    DecentralisedPI,
    PIController,
)
from procrl_runtime.window import (
    StateWindow,
    checked_sample,
)

__all__ = [
    "BOUND_TOLERANCE",
    "DRIFT_AGREEMENT",
    "DRIFT_GAIN_TOLERANCE",
    "DRIFT_MAD_TO_STD",
    "DRIFT_NOISE_SAMPLES",
    "DRIFT_SETTLED",
    "DRIFT_SIGNIFICANCE",
    "DRIFT_WINDOW",
    "FORMAT",
    "INPUT_HISTORY",
    "INPUT_WINDOW",
    "INSTALL_HINT",
    "META_CONTROLLER",
    "META_DIMS",
    "META_FORMAT",
    "META_NETWORK",
    "META_OPERATING_POINT",
    "META_PADDING",
    "META_PI",
    "META_PLANT",
    "META_PLANT_MODEL",
    "META_PROCRL",
    "META_RUN",
    "META_SETPOINT_RANGE",
    "META_SHA256",
    "META_SIGNALS",
    "META_STRUCTURE",
    "META_TRAINING",
    "META_U_MAX",
    "META_U_MIN",
    "META_VERSION",
    "ONNX_FILE",
    "OUTPUT",
    "PADDINGS",
    "READS",
    "TRACKING_SAMPLES",
    "VERSION",
    "DecentralisedPI",
    "DriftMonitor",
    "InternalModel",
    "MultiLoopModel",
    "ODEModel",
    "OnnxController",
    "OperatingPoint",
    "PIController",
    "StateWindow",
    "__version__",
    "checked_sample",
    "function_path",
    "import_function",
    "mismatch_smoothing",
    "model_features",
    "model_from_dict",
    "monitor_for",
    "operating_point_of",
    "prediction",
    "rk4",
    "settling_samples",
]
