"""winchocp: dynamics and optimal control of a winch drum of time-varying mass.

The four cases of the paper (``ex1`` .. ``ex4``) are CasADi DAEs with the rope tension S as
algebraic variable (:mod:`winchocp.models`).  The same DAE is simulated with SUNDIALS
(:func:`simulate`, :mod:`winchocp.simulation`), analysed for the threshold torque
(:func:`threshold`, :mod:`winchocp.thresholds`) and transcribed for optimal control
(:func:`optimize`, :mod:`winchocp.ocp`); maps of many runs are studies
(:func:`outcome_map`, :mod:`winchocp.studies`); the results are frozen dataclasses
(:mod:`winchocp.results`).  matplotlib and scipy are not imported here.
"""
from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

__version__ = "0.1.0"

#: public name -> the subpackage that defines it; imported on first use, so that
#: ``import winchocp`` (and the command line, before it has parsed its arguments) costs
#: next to nothing and a Ctrl-C during the imports is handled like any other
_PUBLIC = {
    "clear_caches": ".caching",
    "ConvergenceError": ".errors", "InfeasibleError": ".errors", "IntegrationError": ".errors",
    "ParameterError": ".errors",
    "MODELS": ".models", "Model": ".models", "get_model": ".models", "register_model": ".models",
    "unregister_model": ".models",
    "optimize": ".ocp",
    "EventRecord": ".results", "OptimalResult": ".results", "OutcomeMap": ".results",
    "ThresholdResult": ".results", "Trajectory": ".results",
    "simulate": ".simulation", "simulate_many": ".simulation",
    "outcome_map": ".studies",
    "sweep": ".thresholds", "threshold": ".thresholds",
}

__all__ = ["ConvergenceError", "EventRecord", "InfeasibleError", "IntegrationError", "MODELS", "Model",
           "OptimalResult", "OutcomeMap", "ParameterError", "ThresholdResult", "Trajectory", "clear_caches",
           "get_model", "optimize", "outcome_map", "register_model", "simulate", "simulate_many", "sweep",
           "threshold", "unregister_model"]


def __getattr__(name: str):
    if name in _PUBLIC:
        value = getattr(import_module(_PUBLIC[name], __name__), name)
        globals()[name] = value  # once: later look-ups are plain attribute reads
        return value
    raise AttributeError(f"module 'winchocp' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))


if TYPE_CHECKING:  # for type checkers and IDEs: the names as if imported eagerly
    from .caching import clear_caches
    from .errors import ConvergenceError, InfeasibleError, IntegrationError, ParameterError
    from .models import MODELS, Model, get_model, register_model, unregister_model
    from .ocp import optimize
    from .results import EventRecord, OptimalResult, OutcomeMap, ThresholdResult, Trajectory
    from .simulation import simulate, simulate_many
    from .studies import outcome_map
    from .thresholds import sweep, threshold
