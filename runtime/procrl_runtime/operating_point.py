"""The operating point a plant's model is written around, and the units of its
signals (:class:`OperatingPoint`): a controller with one speaks the plant's units."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any


class OperatingPoint:
    """The operating point a plant's model is written around, and the units of its
    signals: a controller with one speaks the plant's units at its interface.

    The model, the window, the networks and the internal model work in deviations from
    the operating point; ``step`` takes the measured output and the set-point in the
    plant's units (``y``, ``setpoint``: PV and SP) and returns the input in the plant's
    units (``u``: OP), ``u = u_op + u_deviation``.

    Parameters
    ----------
    u, y : float
        The input and output at the operating point [u unit], [y unit].
    u_name, y_name : str
        The signals' names (the record's columns or tags, e.g. ``FIC101.OP``).
    u_unit, y_unit, time_unit : str
        Their units ("" where unknown).

    Examples
    --------
    >>> point = OperatingPoint(u=40.0, y=60.0, u_unit="%", y_unit="m3/h")
    >>> point.deviation(y=62.0, setpoint=62.5)
    (2.0, 2.5)
    >>> point.plant_u(-1.5)
    38.5
    """

    # a plain class, not a dataclass: this module also runs loaded from its file alone
    FIELDS = ("u", "y", "u_name", "y_name", "u_unit", "y_unit", "time_unit")
    __slots__ = FIELDS

    def __init__(
        self,
        u: float = 0.0,
        y: float = 0.0,
        u_name: str = "u",
        y_name: str = "y",
        u_unit: str = "",
        y_unit: str = "",
        time_unit: str = "",
    ) -> None:
        for name, value in (("u", u), ("y", y)):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"operating_point.{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"operating_point.{name} must be finite, got {value!r}")
        texts = (u_name, y_name, u_unit, y_unit, time_unit)
        for name, value in zip(self.FIELDS[2:], texts, strict=True):
            if not isinstance(value, str):
                raise ValueError(f"operating_point.{name} must be text, got {value!r}")
        for name, value in zip(self.FIELDS, (float(u), float(y), *texts), strict=True):
            object.__setattr__(self, name, value)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("an OperatingPoint does not change: make another")

    def __reduce__(self):  # copies and pickles through __init__ (the attributes are fixed)
        return (OperatingPoint, tuple(self.as_dict().values()))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, OperatingPoint) and self.as_dict() == other.as_dict()

    def __hash__(self) -> int:
        return hash(tuple(self.as_dict().values()))

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={v!r}" for k, v in self.as_dict().items())
        return f"OperatingPoint({fields})"

    @classmethod
    def from_dict(cls, fields: Mapping[str, Any] | None) -> OperatingPoint | None:
        """The point of a plant file, controller file or ONNX metadata (None: none)."""
        if fields is None:
            return None
        unknown = sorted(set(fields) - set(cls.FIELDS))
        if unknown:
            raise ValueError(
                f"operating_point has keys {unknown} this procrl does not know "
                f"(it takes {list(cls.FIELDS)})"
            )
        return cls(**dict(fields))

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.FIELDS}

    def deviation(self, *, y, setpoint):
        """``(y - y_op, setpoint - y_op)``: the measured sample as the model sees it."""
        return y - self.y, setpoint - self.y

    def plant_u(self, u):
        """``u_op + u``: the input in the plant's units."""
        return u + self.u

    def label(self, signal: str) -> str:
        """``"FIC101.PV [m3/h]"``: a signal's name with its unit, for tables and figures."""
        name, unit = (self.y_name, self.y_unit) if signal == "y" else (self.u_name, self.u_unit)
        return f"{name} [{unit}]" if unit else name


def operating_point_of(controller: Any) -> OperatingPoint | None:
    """The operating point a controller speaks (None: it works in deviations)."""
    return getattr(controller, "operating_point", None)
