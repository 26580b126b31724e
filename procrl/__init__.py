"""procrl: deep-RL set-point tracking controllers for discrete-time processes."""

from __future__ import annotations

__version__ = "0.2.0"

from procrl.controller import Controller

__all__ = ["Controller", "__version__"]
