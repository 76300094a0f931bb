"""The threshold torque: the smallest constant torque that winds the whole rope from rest,
its derivative with respect to every parameter (:func:`threshold`), and its continuation
along one parameter (:func:`sweep`)."""
from __future__ import annotations

from .continuation import sweep
from .driver import threshold, threshold_inputs
from .kernel import GRID
from .verify import REL

__all__ = ["GRID", "REL", "sweep", "threshold", "threshold_inputs"]
