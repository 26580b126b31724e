"""procrl's runtime under the name procrl gives it: every name here is
:mod:`procrl_runtime`'s (the distribution ``procrl-runtime``, which procrl depends on),
so ``from procrl.runtime import OnnxController`` and ``from procrl_runtime import
OnnxController`` are the same class."""

from procrl_runtime import *  # noqa: F403
from procrl_runtime import __all__ as _runtime_names

__all__ = [name for name in _runtime_names if name != "__version__"]
