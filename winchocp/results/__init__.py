"""Result dataclasses: frozen, with arrays numpy will not write and read-only mappings
(:class:`ReadOnlyDict`); every result derives from :class:`Result` (``success``,
``status``, ``message``, ``to_dict()``/``to_json()``, a one-line ``repr``).  They import no
solver: the solvers fill them.

Also here for the solvers and the command line: :func:`jsonable` (JSON values of numpy
data), the array and CSV columns of a trajectory, the JSON keys of an optimal control, and
:func:`pack_trajectories` / :func:`unpack_trajectories` (many runs as a few arrays)."""
from __future__ import annotations

from .base import Result, jsonable
from .frozen import ReadOnlyDict
from .maps import OutcomeMap
from .optimal import JSON_FIELDS, MeshInfo, OptimalResult, Verification
from .summary import RunSummary
from .threshold import ThresholdResult
from .trajectory import (ARRAY_FIELDS, CSV_COLUMNS, EventRecord, SolverStats, Trajectory, pack_trajectories,
                         unpack_trajectories)

__all__ = ["ARRAY_FIELDS", "CSV_COLUMNS", "EventRecord", "JSON_FIELDS", "MeshInfo", "OptimalResult", "ReadOnlyDict",
           "Result", "SolverStats", "ThresholdResult", "Trajectory", "Verification", "jsonable", "pack_trajectories",
           "unpack_trajectories", "RunSummary", "OutcomeMap"]
