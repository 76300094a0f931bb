"""winchocp: dynamics and optimal control of a winch drum of time-varying mass.

The four cases of the paper (``ex1`` .. ``ex4``) are CasADi DAEs with the rope tension S as
algebraic variable (:mod:`winchocp.models`).  The same DAE is simulated with SUNDIALS
(:func:`simulate`, :mod:`winchocp.simulation`), analysed for the threshold torque
(:func:`threshold`, :mod:`winchocp.thresholds`) and transcribed for optimal control
(:func:`optimize`, :mod:`winchocp.ocp`); the results are frozen dataclasses
(:mod:`winchocp.results`).  matplotlib and scipy are not imported here.
"""
from __future__ import annotations

from .caching import clear_caches
from .errors import ConvergenceError, InfeasibleError, IntegrationError, ParameterError
from .models import MODELS, Model, get_model, register_model, unregister_model
from .ocp import optimize
from .results import EventRecord, OptimalResult, ThresholdResult, Trajectory
from .simulation import simulate, simulate_many
from .thresholds import sweep, threshold

__version__ = "0.1.0"

__all__ = ["ConvergenceError", "EventRecord", "InfeasibleError", "IntegrationError", "MODELS", "Model",
           "OptimalResult", "ParameterError", "ThresholdResult", "Trajectory", "clear_caches", "get_model",
           "optimize", "register_model", "simulate", "simulate_many", "sweep", "threshold",
           "unregister_model"]
