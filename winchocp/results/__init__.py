"""Result dataclasses: frozen, numpy arrays, ``status``, ``message``, ``to_dict``/``to_json``."""
from __future__ import annotations

from importlib import import_module

from .trajectory import EventRecord, SolverStats, Trajectory

_LAZY = {"ThresholdResult": ".threshold", "OptimalResult": ".optimal"}


def __getattr__(name):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name], __name__), name)
    raise AttributeError(name)


__all__ = ["EventRecord", "OptimalResult", "SolverStats", "ThresholdResult", "Trajectory"]
