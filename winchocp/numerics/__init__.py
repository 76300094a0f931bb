"""Calling CasADi from numpy: buffered calls, a numpy replay of SX functions on many
columns, the SUNDIALS integration methods and the one cached integrator factory, and
CasADi's and SUNDIALS' messages kept off the terminal.

These helpers know nothing of the models; every solver of the package uses them.
"""
from __future__ import annotations

from .buffers import Buffered, buffered, forget
from .integrators import integrator
from .methods import CVODES, IDAS, METHODS, Method, get_method
from .replay import Vectorized, evaluate
from .stderr import captured_stderr

__all__ = ["Buffered", "CVODES", "IDAS", "METHODS", "Method", "Vectorized", "buffered", "captured_stderr",
           "evaluate", "forget", "get_method", "integrator"]
