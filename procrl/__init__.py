"""procrl: deep-RL set-point tracking controllers for discrete-time processes."""

from __future__ import annotations

__version__ = "0.19.0"

__all__ = ["Controller", "OnnxController", "__version__"]


def __getattr__(name: str):
    # imported on first use: Controller needs torch, OnnxController the runtime alone
    if name == "Controller":
        from procrl.rl.controller import Controller

        return Controller
    if name == "OnnxController":  # the runtime's (procrl_runtime), numpy and onnxruntime
        from procrl_runtime import OnnxController

        return OnnxController
    raise AttributeError(f"module 'procrl' has no attribute {name!r}")
