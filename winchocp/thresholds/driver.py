"""Threshold torque: the smallest constant M that winds the whole rope from rest, and dM*/dp.

``threshold(case, params, options)`` solves a regular characterisation ``G(M) = 0`` by Newton
with forward sensitivities (docs/model.md, "Threshold torque").  Everything is derived from
the case's DAE (``Model.dae``): the acceleration ``a(t, x, v; p)`` with the tension S
eliminated (``DAE.ode_explicit``), nothing is re-derived by hand.  Sensitivities come from
the variational equations dY/dtheta' = f_y Y + f_theta, built symbolically from the same
expressions and integrated together with the state by CVODES in one call (so one
"integrator call" is one CVODES run, nominal and sensitivities together).

Characterisations (units: M in N m, x in m, t in s, v in m/s, w in m^2/s^2), one module each:

* ``static`` (case 1, 2; case 3 with thin rope; :mod:`winchocp.thresholds.static`):
  ``G(M) = a(x0, v=0; M)``, the torque that balances the gravity torque ms(x0) g r(x0) at
  the start (eq. 3.6, 3.10), chosen when w(x; M*) = v^2 stays positive on (x0, l].
* ``x-domain`` (autonomous cases, eq. 3.24/3.25; :mod:`winchocp.thresholds.xdomain`): with x
  as independent variable, w = v^2 obeys ``dw/dx = 2 a(x, v)`` and, because
  a = A(x) + B(x) v^2 (checked), the linear ODE ``dw/dx = 2 (A + B w)``.
  ``G(M) = min_x w(x; M)``; at the root w = dw/dx = 0 at x*, an unstable equilibrium that
  the threshold trajectory approaches as t -> infinity.  w is affine in M, so
  Mc(x) = M - w(x; M)/w_M(x) is the torque that makes w(x) vanish and M* = max_x Mc: a
  survey on a grid seeds Newton on [w(x*), dw/dx(x*)] = 0 with M eliminated (safeguarded by
  a bracket on x*); a second survey at M* confirms that x* is the global minimum.
* ``time-domain`` (case 4, eq. 3.33, explicit in t; :mod:`winchocp.thresholds.timedomain`):
  ``G(M) = v(T; M)`` at a late time T.  In case 4 no finite-time tangency exists: wherever
  v = a = 0, v'' = da/dt = -M alpha / (r^2 (Mb + m)) < 0, so min_t v(t; M) only tends to 0
  as M -> M*+ (with t_min -> infinity).  The threshold trajectory follows the moving
  equilibrium ms g r(t) = M to x -> l; the roots M_T converge like exp(-lambda T) (lambda:
  growth rate of the unstable mode) and T is raised until the extrapolated change is below
  ``htol`` M* (Newton safeguarded by a sign bracket).

The kernel's ``kind`` picks the search (:data:`SEARCHES`): ``x`` (autonomous) solves the
static or the x-domain characterisation, ``time`` the time-domain one.
dM*/dp = -(dG/dp)/(dG/dM) at the root (envelope theorem: dG/dx* = 0).
"""
from __future__ import annotations

import math
import time
from typing import Any, Mapping

import numpy as np

from .. import checks, interrupts
from ..errors import IntegrationError, ParameterError, unknown_name
from ..models import get_model
from ..results import ThresholdResult
from .kernel import GRID, Kernel, kernel
from .search import Search, Solution
from .timedomain import TimeDomainSearch
from .verify import REL, verification_runs
from .xdomain import XDomainSearch

#: most survey points accepted (``grid``): memory grows by ~1 KB a point, 70-190 MB at this
#: maximum (cases 1-4, measured peak resident size of a whole threshold computation)
MAX_GRID = 100_000

#: the search of each kernel kind: ``x`` (autonomous: static or x-domain), ``time`` (time domain)
SEARCHES: dict[str, type[Search]] = {"x": XDomainSearch, "time": TimeDomainSearch}


def search_for(K: Kernel, values: dict, max_torque: float = math.inf, htol: float = 1e-12) -> Search:
    """The search of the kernel's kind for the checked ``values`` (:data:`SEARCHES`)."""
    return SEARCHES[K.kind](K, values, max_torque, htol)


def threshold_inputs(model, params: Mapping[str, Any] | None = None,
                     options: Mapping[str, Any] | None = None) -> tuple[dict, dict]:
    """The checked (values, options) of a threshold computation: every name but ``M`` (the
    unknown), from rest, with rope left to wind; a name in both mappings must agree."""
    params = checks.mapping("params", params, "{'gr': 0.02}")
    options = checks.mapping("options", options, "{'bending': False}")
    for name in options:  # a physical value belongs in params: in options it would pass unnoticed
        if name not in model.option_map:
            raise unknown_name(f"option of case {model.name}", name, model.option_map)
    for name in set(params) & set(options):
        if params[name] != options[name]:
            raise ParameterError(name, f"given as {params[name]!r} in params and {options[name]!r} "
                                 "in options", "one value")
    merged = {**params, **options}
    if "M" in merged:
        raise ParameterError("M", "is the unknown of the threshold computation and cannot be set",
                             "any parameter of the case except M")
    values, opts = model.resolve(merged, hidden=("M",))
    if values["v0"] != 0.0:
        raise ParameterError("v0", f"{values['v0']!r}: the threshold is defined from rest", "0")
    if values["x0"] >= values["l"]:
        raise ParameterError("x0", f"{values['x0']!r}: the rope is already wound", f"0 <= x0 < l = {values['l']:g}")
    return values, opts


@interrupts.surfaced
def threshold(case, params: Mapping[str, Any] | None = None, options: Mapping[str, Any] | None = None,
              *, rtol: float = 1e-11, atol: float = 1e-13, verify: bool = True,
              max_torque: float | None = None, htol: float = 1e-12, grid: int = GRID,
              start: ThresholdResult | None = None) -> ThresholdResult:
    """The threshold torque M* (N m) of ``case`` and dM*/dp for every physical parameter.

    ``params`` and ``options`` map names to values (options may also be given in ``params``);
    missing ones take the paper's defaults.  ``M`` is the unknown and cannot be set; the start
    is from rest (``v0 = 0``) at ``x0`` (default 0).  ``rtol`` (relative, in
    [1e-14, 1e-3)) and ``atol`` (absolute, in [1e-30, 1e-3), on the integrated states: x in
    m and v in m/s in the time domain, w = v^2 in m^2/s^2 in the x-domain) are the CVODES
    tolerances.  Their floors are those of :func:`winchocp.simulate` (``checks.RTOL_MIN``,
    ``checks.ATOL_MIN``); their ceiling, 1e-3 rather than simulate's 1, keeps the
    integration tight, since Newton's residual G(M) and its derivatives are integrated
    values and a loose integration leaves them too noisy to converge on.  ``htol`` (in
    [1e-15, 1e-3)) is the relative horizon error allowed
    in the time domain.  The search range is [ms(x0) g r(x0), ``max_torque``] (default 100
    times the static maximum of the gravity torque; in the time domain, of the gravity torque
    at x0 after the first Newton horizon if that is larger).  ``verify`` simulates at
    M*(1 -+ 1e-6) (:func:`winchocp.simulate`).  ``grid``: output points of the survey runs
    that seed Newton, 50 .. :data:`MAX_GRID` = 100,000 (each point holds the state and its
    sensitivities of every survey run; at the maximum a threshold of cases 1-4 takes
    1.3-2.4 s and 70-190 MB, at 10**6 points cases 3 and 4 take 5-13 s and 0.3-0.8 GB).
    ``start``, a previous result of the same case (one of
    another case is refused), warm-starts Newton (continuation).  ``options`` holds option
    names only.

    Raises :class:`ParameterError` for bad input and :class:`InfeasibleError` when no
    threshold is in reach (beyond the search range, or the rope goes slack first).
    """
    started = time.perf_counter()
    model = get_model(case)
    values, opts = threshold_inputs(model, params, options)
    rtol, atol, htol = _tolerances(rtol, atol, htol)
    # the survey finds the minimum of the speed along the run; a handful of points misses it
    grid = checks.integer("grid", grid, 50, MAX_GRID, allowed=f"an integer in [50, {MAX_GRID}] (default 401; "
                          "the survey's memory grows with it)")
    verify = checks.flag("verify", verify)
    if max_torque is not None:
        max_torque = checks.number("max_torque", max_torque, 0.0, math.inf, low_open=True, high_open=True,
                                   allowed="a finite number > 0 (N m)")
    K = kernel(model, opts, float(rtol), float(atol), int(grid))
    search = search_for(K, values, math.inf, float(htol))
    tmax = search.static_max()
    search.max_torque = float(max_torque) if max_torque is not None else 100.0 * search.torque_scale(tmax)
    if start is not None and not isinstance(start, ThresholdResult):
        raise ParameterError("start", f"{type(start).__name__} is not a ThresholdResult", "a ThresholdResult")
    if start is not None and start.case != model.name:
        raise ParameterError("start", f"a result of case {start.case}, not of {model.name}",
                             f"a ThresholdResult of case {model.name}")
    try:
        solution = search.solve(start)
    except IntegrationError:
        if start is None:
            raise
        # a continuation guess too far off (a coarse sweep of case 4's alpha predicts M = 8597
        # for a threshold of 1554, which runs the integration out of its domain): from the start, cold
        solution = search.solve(None)
    search.check_range(solution.threshold, solved=True)
    search.slack_check(solution)
    elapsed = time.perf_counter() - started
    verified, status, message = {"below": None, "above": None}, "unverified", ""
    if verify:
        verified, notes = verification_runs(model, values, opts, float(solution.threshold),
                                            solution.passage_time(REL))
        ok = verified["above"] == "fully_wound" and verified["below"] != "fully_wound"
        status = "verified" if ok else "verification_failed"
        message = f"simulations at M*(1 -+ {REL:g}): {notes}"
    return ThresholdResult(
        case=model.name, params={k: v for k, v in values.items() if k != "M"}, options=dict(opts),
        threshold=float(solution.threshold), verified=verified, status=status, message=message,
        static_max=float(tmax), elapsed=elapsed, rtol=float(rtol), atol=float(atol),
        **_solution_fields(search, solution))


def _tolerances(rtol, atol, htol) -> tuple[float, float, float]:
    """The checked rtol, atol and htol of :func:`threshold`."""
    rtol = checks.number("rtol", rtol, checks.RTOL_MIN, 1e-3, high_open=True,
                         allowed=f"a number with {checks.RTOL_MIN:g} <= rtol < 0.001",
                         below="is below what double precision resolves")
    atol = checks.number("atol", atol, checks.ATOL_MIN, 1e-3, high_open=True,
                         allowed=f"a number with {checks.ATOL_MIN:g} <= atol < 0.001",
                         below="is below what the integrators resolve on these states")
    htol = checks.number("htol", htol, 1e-15, 1e-3, high_open=True)
    return rtol, atol, htol


def _solution_fields(search: Search, solution: Solution) -> dict[str, Any]:
    """The fields of the :class:`ThresholdResult` that come from the solved characterisation."""
    names = search.K.names
    sens = {n: float(solution.sensitivities[i]) + 0.0 for i, n in enumerate(names) if n != "M"}  # + 0.0: no -0
    dx = solution.touching_sensitivities
    return dict(
        sensitivities=sens, method=solution.method, characterisation=solution.characterisation(),
        iterations=search.iterations, integrations=search.calls,
        touching={"t": solution.touching_t, "x": float(solution.touching_x)},
        static_torque=float(search.static_torque()), residual=float(solution.residual),
        error_estimate=float(solution.error), history=np.array(search.history), horizon=solution.horizon,
        touching_sensitivities={} if dx is None else {n: float(dx[i]) for i, n in enumerate(names) if n != "M"})
