"""Optimal hoisting: direct collocation of a model's DAE, solved by IPOPT, for the
time-optimal, minimum-effort and minimum-peak-torque problems (:func:`optimize`)."""
from __future__ import annotations

from .driver import MAX_FIRST_INTERVALS, optimize
from .problem import DEFAULT_MMAX, DEFAULT_T, OBJECTIVES, OCP_PARAMETERS, check_request, default_T, ocp_parameters

__all__ = ["DEFAULT_MMAX", "DEFAULT_T", "MAX_FIRST_INTERVALS", "OBJECTIVES", "OCP_PARAMETERS", "check_request",
           "default_T", "ocp_parameters", "optimize"]
