"""winchocp: dynamics and optimal control of a winch drum of time-varying mass.

The four cases of the paper (``ex1`` .. ``ex4``) are CasADi DAEs with the rope tension S as
algebraic variable (:mod:`winchocp.models`).  The same DAE is simulated with SUNDIALS
(:func:`simulate`), transcribed for optimal control (:func:`optimize`) and analysed for the
threshold torque (:func:`threshold`).  matplotlib and scipy are not imported here.
"""
from __future__ import annotations

from .caching import clear_caches
from .errors import ConvergenceError, InfeasibleError, IntegrationError, ParameterError
from .models import MODELS, get_model
from .results import EventRecord, Trajectory
from .simulate import simulate, simulate_many
from .threshold import sweep, threshold
from .optimize import optimize
from .results.threshold import ThresholdResult
from .results.optimal import OptimalResult

__version__ = "0.1.0"

__all__ = ["ConvergenceError", "EventRecord", "InfeasibleError", "IntegrationError", "MODELS", "OptimalResult",
           "ParameterError", "ThresholdResult", "Trajectory", "clear_caches", "get_model", "optimize",
           "simulate", "simulate_many", "sweep", "threshold"]
