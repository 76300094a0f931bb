"""Result dataclasses: frozen, read-only numpy arrays, ``status``, ``message``,
``to_dict()``/``to_json()``.  They import no solver: the solvers fill them."""
from __future__ import annotations

from .optimal import MeshInfo, OptimalResult, Verification
from .threshold import ThresholdResult
from .trajectory import EventRecord, SolverStats, Trajectory

__all__ = ["EventRecord", "MeshInfo", "OptimalResult", "SolverStats", "ThresholdResult", "Trajectory",
           "Verification"]
