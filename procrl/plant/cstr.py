"""The exothermic CSTR's right-hand side (``plant=cstr``): it lives in the runtime
(:mod:`procrl_runtime.cstr`), where a reactor controller's nonlinear internal model
integrates it without torch; here under the name the plant configs give."""

from procrl_runtime.cstr import array_library, cstr

__all__ = ["array_library", "cstr"]
