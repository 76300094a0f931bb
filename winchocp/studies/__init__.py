"""Studies over many runs, a layer above the solvers: outcome maps of constant-torque runs on
a grid of two parameters (:func:`outcome_map`), with the threshold curve where the torque is
an axis, and the checkpoint folder that lets an interrupted map be finished."""
from __future__ import annotations

from .checkpoint import Checkpoint
from .maps import CHUNK_CELLS, MAX_CELLS, Axis, grid_axis, outcome_labels, outcome_map

__all__ = ["Axis", "CHUNK_CELLS", "Checkpoint", "MAX_CELLS", "grid_axis", "outcome_labels", "outcome_map"]
