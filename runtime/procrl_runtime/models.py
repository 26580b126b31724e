"""The internal model a controller file records, rebuilt from its fields
(:func:`model_from_dict`: ``kind`` names the class)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from procrl_runtime.linear_model import InternalModel
from procrl_runtime.multi_loop import MultiLoopModel
from procrl_runtime.ode_model import ODEModel


def model_from_dict(fields: Mapping[str, Any]) -> InternalModel | MultiLoopModel:
    """The internal model a controller file or an exported model records (``kind``
    tells which class)."""
    if fields.get("kind") == "multi_loop_model":
        return MultiLoopModel.from_dict(fields)
    if fields.get("kind") == "ode_model":
        return ODEModel.from_dict(fields)
    return InternalModel.from_dict(fields)
