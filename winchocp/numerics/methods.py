"""The SUNDIALS integration methods, one class each (in the spirit of scipy's
``integrate._ivp`` solvers): what differs between IDAS on the DAE and CVODES on its ODE form.

A :class:`Method` says which form of a model's DAE it integrates (``explicit``: the ODE form
with the tension S eliminated), whether the integrator has algebraic states (inputs ``z0``,
outputs ``zf``), its CasADi options for given tolerances, and how one call starts
(:meth:`Method.call`: IDAS retries a failed consistent initialisation).  The public
functions take a method by name or as an object and convert it once with
:func:`get_method`; everything below them passes the object on.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..errors import ParameterError
from .stderr import captured_stderr

#: names of the methods, as the public functions accept them (in any letter case)
METHODS = ("idas", "cvodes")


class Method:
    """A CasADi ``integrator`` plugin and what the package asks of it.

    Subclasses set ``name`` (CasADi's plugin name), ``explicit`` (integrates the ODE form,
    ``dae.dict(explicit=True)``) and ``algebraic`` (has algebraic states), and extend
    :meth:`options`.  Two methods are equal if they are of the same class.
    """

    name: str = ""
    explicit: bool = False
    algebraic: bool = False

    def spec(self, dae) -> dict:
        """The CasADi problem dict of a :class:`~winchocp.models.DAE` in this method's form."""
        return dae.dict(explicit=self.explicit)

    def options(self, rtol: float, atol: float, max_num_steps: int = 50000) -> dict:
        """CasADi options: relative and absolute tolerances, the step limit (per output
        interval) and SUNDIALS' warnings off."""
        return {"abstol": atol, "reltol": rtol, "max_num_steps": max_num_steps,
                "disable_internal_warnings": True}

    def call(self, function: Callable, x0, z0, p) -> list:
        """``function(x0, z0, p)`` (an integrator or its buffered caller) with SUNDIALS'
        messages appended to a raised RuntimeError (:func:`captured_stderr`).  ``z0`` is
        ignored by a method without algebraic states (its empty input gets 0)."""
        with captured_stderr():
            return function(x0, z0 if self.algebraic else 0.0, p)

    def __eq__(self, other: Any) -> bool:
        return type(other) is type(self)

    def __hash__(self) -> int:
        return hash((type(self).__qualname__, self.name))

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class IDAS(Method):
    """IDAS (variable-order BDF) on the DAE, S algebraic.

    Error control is on the differential states only (``suppress_algebraic``): S follows
    from them (index 1), and near x = l, where S -> 0, a tight absolute tolerance on S would
    ask for x beyond double precision.
    """

    name, explicit, algebraic = "idas", False, True

    def options(self, rtol: float, atol: float, max_num_steps: int = 50000) -> dict:
        return {**super().options(rtol, atol, max_num_steps), "suppress_algebraic": True}

    def call(self, function: Callable, x0, z0, p) -> list:
        """As :meth:`Method.call`, with ``z0`` the exact consistent algebraic values:
        IDACalcIC then only has to find the state derivatives, but its line search fails
        now and then on values that are already consistent (near x = l).  On that failure
        the call is repeated with ``z0`` offset by ``1 + |z0|``, which IDACalcIC corrects in
        one Newton step (the algebraic equations are affine in the algebraic states)."""
        try:
            return super().call(function, x0, z0, p)
        except RuntimeError as err:
            if "IDACalcIC" not in str(err):
                raise
        return super().call(function, x0, z0 + 1.0 + np.abs(z0), p)


class CVODES(Method):
    """CVODES on the ODE form, S eliminated: Adams-Moulton with functional iteration (the
    equations are not stiff, and no Jacobian is needed)."""

    name, explicit, algebraic = "cvodes", True, False

    def options(self, rtol: float, atol: float, max_num_steps: int = 50000) -> dict:
        return {**super().options(rtol, atol, max_num_steps), "linear_multistep_method": "adams",
                "nonlinear_solver_iteration": "functional"}


_BY_NAME = {method.name: method for method in (IDAS(), CVODES())}


def get_method(method: str | Method) -> Method:
    """The :class:`Method` of a name (``idas`` or ``cvodes``, any letter case); a Method
    is returned as it is.  Anything else raises
    :class:`~winchocp.errors.ParameterError` naming ``method``."""
    if isinstance(method, Method):
        return method
    if isinstance(method, str):
        method = method.lower()
        if method in _BY_NAME:
            return _BY_NAME[method]
    raise ParameterError("method", f"{method!r} is not a known integrator", " or ".join(METHODS))
