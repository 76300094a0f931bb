"""The threshold torque: the smallest constant torque that winds the whole rope from rest,
its derivative with respect to every parameter (:func:`threshold`), and its continuation
along one parameter (:func:`sweep`)."""
from __future__ import annotations

from .kernel import GRID
from .driver import REL, sweep, threshold, threshold_inputs

__all__ = ["GRID", "REL", "sweep", "threshold", "threshold_inputs"]
