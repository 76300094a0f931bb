"""Independent optima of the work-precision benchmark (benchmarks/bench_optimize.py).

Imported from the tests (nothing there uses winchocp's optimal-control code):

- ``time`` of cases 1, 3 and 4: the shooting solution on the known arc structure of
  ``tests/test_ocp_reference.py`` (:func:`reference_time_optimum`: DOP853 on the
  hand-written right-hand sides of ``tests/reference.py``, rtol 1e-12, the one free junction
  by brentq; its accuracy 3e-13 or better); case 1 is checked against its closed form
  (``tests/test_optimize.py``: full torque, then free fall);
- ``effort`` of case 1: ``tests/test_optimize.py``'s shooting on the costates of
  Pontryagin's conditions (M = Mmax on [0, ts], then the interior torque; matrix
  exponentials, brentq on ts, Gauss-Legendre quadrature of J: exact to round-off; it
  checks that the constraints it ignores stay inactive).  At T = 15 s it agrees with the
  ``solve_bvp`` reference of tests/test_ocp_reference.py (tol 1e-8) to 4e-12.
"""
from __future__ import annotations

import sys
from pathlib import Path

_TESTS = Path(__file__).resolve().parents[1] / "tests"
if str(_TESTS) not in sys.path:
    sys.path.insert(0, str(_TESTS))

from test_ocp_reference import STRUCTURES, reference_time_optimum  # noqa: E402
from test_optimize import reference_effort, reference_time  # noqa: E402

MMAX = 80.0


def references(T_effort: float, problems, Mmax: float = MMAX) -> dict:
    """{(case, objective): optimum} for ``problems`` (``time`` of any case whose structure
    tests/test_ocp_reference.py lists, ``effort`` of ex1 at ``T_effort``)."""
    out = {}
    for case, objective in problems:
        if objective == "time":
            out[(case, "time")] = reference_time_optimum(case, STRUCTURES[case], Mmax)["T"]
        elif (case, objective) == ("ex1", "effort"):
            out[(case, objective)] = reference_effort(T_effort, Mmax)[0]
        else:
            raise NotImplementedError((case, objective))
    if ("ex1", "time") in out:      # the shooting against the closed form
        closed = reference_time(Mmax)[0]
        check = abs(out[("ex1", "time")] - closed) / closed
        assert check < 1e-12, check
    return out
