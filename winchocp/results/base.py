"""Shared serialisation of result dataclasses."""
from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import numpy as np


def jsonable(value: Any) -> Any:
    """Convert numpy arrays/scalars, dataclasses and non-finite floats to JSON values."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        if hasattr(value, "to_dict"):
            return value.to_dict()
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def freeze_arrays(result: Any) -> None:
    """Make the numpy arrays of a result dataclass read-only, those inside its dict and tuple
    fields too: frozen means the numbers as well, not only the attributes (``res.M[:] = 0``
    used to change what ``torque_schedule()`` returned).  In place: an array handed to
    ``dataclasses.replace`` becomes read-only itself."""
    def walk(value: Any) -> None:
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
        elif isinstance(value, dict):
            for v in value.values():
                walk(v)
        elif isinstance(value, (list, tuple)):
            for v in value:
                walk(v)
    for f in dataclasses.fields(result):
        walk(getattr(result, f.name))


class ResultMixin:
    """``to_dict`` / ``to_json`` for frozen result dataclasses, whose arrays are read-only."""

    def __post_init__(self) -> None:
        freeze_arrays(self)

    def __setstate__(self, state: dict) -> None:  # pickle, copy.deepcopy: read-only again
        self.__dict__.update(state)
        freeze_arrays(self)

    def to_dict(self) -> dict:
        return {f.name: jsonable(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def to_json(self, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent)
