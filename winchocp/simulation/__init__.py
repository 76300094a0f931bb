"""Simulation of a model with SUNDIALS: IDAS on the DAE, CVODES on its ODE form, with
located events; single runs (:func:`simulate`) and batches (:func:`simulate_many`)."""
from __future__ import annotations

from ..numerics import METHODS
from .driver import ATOL_MIN, MAX_POINTS, RTOL_MIN, simulate, simulate_many
from .engines import ENGINES
from .estimates import supported_digits
from .parallel import cluster_executor

__all__ = ["ATOL_MIN", "ENGINES", "MAX_POINTS", "METHODS", "RTOL_MIN", "cluster_executor", "simulate",
           "simulate_many", "supported_digits"]
