"""procrl: deep-RL set-point tracking controllers for discrete-time processes."""

from __future__ import annotations

__version__ = "0.18.0"

__all__ = ["Controller", "__version__"]


def __getattr__(name: str):
    # Controller needs torch; imported on first use, so ``procrl.runtime`` (numpy and
    # onnxruntime only) can run where torch is not installed.
    if name == "Controller":
        from procrl.rl.controller import Controller

        return Controller
    raise AttributeError(f"module 'procrl' has no attribute {name!r}")
