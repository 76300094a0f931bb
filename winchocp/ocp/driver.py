"""Optimal hoisting profiles: time-optimal, minimum-effort and minimum-peak torque.

:func:`optimize` solves, for one case (a registered model),

- ``time``:   min T,
- ``effort``: min integral of M^2 dt over a fixed T,
- ``peak``:   min max ``|M|`` over a fixed T,

subject to the case's DAE (S algebraic), x(0) = x0, v(0) = v0, x(T) = ``target``, v(T) = 0,
``|M| <= Mmax``, the taut-rope path constraint S/ms >= ``taut_margin``, 0 <= x <= l and the
optional ``|v| <= v_max`` and torque-rate bound ``dM_max``.

Method (see :mod:`winchocp.ocp.transcription` for the transcription, :mod:`winchocp.ocp.arcs`
for the kinds of arc, :mod:`winchocp.ocp.solves` and :mod:`winchocp.ocp.refine` for the
stages):

1. a constant torque that hoists, simulated with IDAS (:func:`winchocp.simulate`), gives
   the initial guess (stretched to T when T is fixed);
2. a first solve on a uniform mesh, one arc per model mode (case 2: ground, then hanging,
   the junction where the mode guard vanishes, with free phase durations);
3. the arc structure is read from that solution -- torque at a bound (``upper``/``lower``),
   boundary arc of the taut-rope constraint (``taut``), of the speed bound (``speed``) or
   interior -- and the problem is re-solved with every arc a phase of its own, the
   switching times being unknowns: bang arcs carry the bound torque, boundary arcs the
   torque that keeps the constraint active (an algebraic unknown at every node), interior
   arcs the chosen torque representation on a mesh equidistributed for its variation (a
   bang arc next to an interior arc stays part of it: its junction is then reported from
   where the torque meets the bound);
4. the arc meshes are refined until the objective error estimate is below ``tol`` and the
   re-simulation passes ``state_tol`` and ``path_tol``: doubled, with the estimate from the
   last two meshes and the expected order; for ``effort`` with piecewise-constant torques
   the next mesh is instead the one predicted to meet ``tol`` / 2 by the a-posteriori error
   functional sum h^3 M'^2 / 12 of the last solve (:func:`winchocp.ocp.structure.projection_error`,
   the mesh sizes on a 2^(k/4) ladder so that re-solves reuse the cached NLPs), and the
   estimate is c times that functional on the new mesh, c fitted to the change of the
   objective between the two meshes (Richardson's extrapolation with the functional in
   place of h^2; c is 1.0-1.06 for case 1, the functional alone within 5 % of the error).

Every NLP is built once per structure and cached (:func:`winchocp.ocp.transcription.transcription`);
a cached NLP last solved for numbers within 10 % restarts IPOPT from that primal-dual
solution (a re-solve after a parameter change), and a first mesh of 200 or more intervals is
started from a 50-interval solve.

For case 1 ``time`` the structure is full torque, then the S = 0 arc (the hanging rope falls
freely); with 10 intervals per arc T is right to ~1e-9 relative.

Verification: the optimal control -- the piecewise-constant, linear or bound torque, and on
boundary arcs the feedback that holds the constraint active -- is re-simulated with IDAS
(rtol = 1e-13, atol = 1e-15, relaxed step by step to rtol 1e-10 only if IDAS fails) from the
initial state, restarted at every torque step, with the work of the torque as a third state
(see :mod:`winchocp.ocp.verify`).  The result reports ``x_error``, ``v_error`` and the
largest path violation on a grid of 8 sub-steps per interval.  The hoist is open-loop
unstable (the gravity torque falls as rope is wound: errors grow like exp(sqrt(g rho /
(m + Mb/2)) t) in case 1), so long fixed T limit what any re-simulation can confirm: case 1
``effort`` at T = 15 s amplifies by ~5e3, and its re-simulation ends 9e-9 m from the true
end of the replayed control (4.4e-8 m off target, against state_tol 1e-7).

Infeasible requests raise :class:`~winchocp.errors.InfeasibleError` with the reason: a
torque bound at or below the holding torque, a ``T`` shorter than the minimum time, a
``taut_margin`` that forbids braking, an initial speed above ``v_max``; a ``target`` outside
[0, l] raises :class:`~winchocp.errors.ParameterError`.
"""
from __future__ import annotations

import math
import time
from typing import Any, Mapping

from .. import checks, interrupts
from ..errors import ParameterError
from .arcs import CONTROL_KINDS
from .output import optimal_result
from .problem import Problem, build_problem
from .refine import MAX_INTERVALS, MAX_REFINEMENTS, PATH_TOL, STATE_TOL, objective_tol, refine as refine_meshes, verified
from .sensitivity import optimum_sensitivities, sensitivity_units
from .solves import (WARM, SolveLog, check_final_time, first_solve, structured_solve, warm_structured_solve,
                     with_default_final_time)
from .verify import verify

__all__ = ["MAX_FIRST_INTERVALS", "optimize"]

#: largest first mesh accepted (an NLP of ~3e5 unknowns; 800 intervals take ~0.6 s)
MAX_FIRST_INTERVALS = 25_000


@interrupts.surfaced
def optimize(case, objective: str = "time", params: Mapping[str, Any] | None = None,
             bounds: Mapping[str, Any] | None = None, intervals: int = 100, degree: int = 3, *,
             tol: float | None = None, state_tol: float = STATE_TOL, path_tol: float = PATH_TOL,
             refine: bool = True, max_refinements: int = MAX_REFINEMENTS,
             verify_result: bool = True, control: str = "constant",
             max_intervals: int = MAX_INTERVALS, sensitivities: bool = False):
    """Solve an optimal hoisting problem; return :class:`~winchocp.results.OptimalResult`.

    ``case``: a registered model's name or alias.  ``objective``: ``time`` (min T),
    ``effort`` (min of the integral of M^2 over a fixed ``T``) or ``peak`` (min max ``|M|`` over
    a fixed ``T``).  ``params``: model parameters and options (paper data by default) and
    the problem's parameters ``Mmax`` (N m, default 80; at most the torque that accelerates
    the rope by :data:`~winchocp.ocp.problem.MAX_ACCELERATION` = 20 g at the start), ``T``
    (s, default the model's :attr:`~winchocp.models.Model.ocp_T`, or twice the minimum
    hoisting time where it declares none), ``target`` (m, default l), ``taut_margin``
    (N/kg, default 0), ``v_max`` (m/s) and ``dM_max`` (N m/s; both unbounded by default);
    the latter may also be given in ``bounds``.  ``objective`` and ``control`` are not
    case-sensitive.  ``intervals`` (2 ..
    :data:`MAX_FIRST_INTERVALS` = 25,000), ``degree`` (1 .. 9): the first, uniform Radau IIA
    mesh (``max_intervals``, 2 .. :data:`MAX_FIRST_INTERVALS`, bounds the refined meshes only;
    at 25,000 a refinement takes 35-50 s and 1.0-1.2 GB).

    ``control``: the torque on interior arcs, ``constant`` (piecewise constant per
    interval, the default) or ``linear`` (continuous piecewise linear); bang arcs carry the
    bound, boundary arcs the torque that holds the constraint active.

    ``refine`` (default): detect the arc structure, re-solve with the switching times as
    unknowns and refine the arc meshes (doubled, or for ``effort`` with piecewise-constant
    torques to the size predicted by the error functional; interior arcs equidistributed
    for the torque's variation) until the objective has converged to ``tol`` -- a relative
    (dimensionless) error estimated from two meshes and the expected order (or the
    calibrated functional, see the module doc); default :data:`~winchocp.ocp.refine.TOL` =
    1e-7, or :data:`~winchocp.ocp.refine.TOL_CONSTANT` = 1e-5 while an interior arc is
    piecewise constant (its objective converges at O(h^2)) -- and the IDAS re-simulation
    meets ``state_tol`` (m and m/s, 1e-7) and ``path_tol`` (1e-7, in the units of
    ``max_path_violation``: N/kg for S/ms, N m for ``|M|``, m/s for ``|v|``), within
    ``max_refinements`` refinements and ``max_intervals`` intervals.  With ``dM_max`` no
    structure is detected (the arcs stay free) and only the mesh is refined.
    ``verify_result=False`` skips the re-simulation.  A fixed ``T`` is first checked against
    the minimum time.

    ``status`` is ``optimal`` only where refined *and* re-simulated within the tolerances,
    ``unverified`` where a check was skipped and none failed (:func:`result_status`).
    ``sensitivities=True``: d(optimum)/d(parameter) for every parameter, in the result's
    ``sensitivities``, by the envelope theorem on the final NLP (:mod:`~winchocp.ocp.sensitivity`).

    Every NLP is built once per case, option set and mesh and kept: a later call restarts
    IPOPT from its last solution when the numbers changed by less than 10 % (a re-solve), so
    its answer agrees with a fresh process's within the tolerances above, not bit for bit;
    an identical repeated call returns the identical result (no IPOPT iteration).  Such a
    re-solve with ``refine`` starts from the earlier call's arc-structured NLP, skipping the
    uniform mesh (``history`` then begins with ``warm restart``), when its solution keeps
    that arc structure; otherwise the whole method runs.  ``winchocp.clear_caches()``
    forgets them.
    """
    from ..results import OptimalResult

    t_start = time.perf_counter()
    (max_refinements, max_intervals, intervals, degree, tol, state_tol, path_tol, refine, verify_result,
     control, objective) = _checked_settings(max_refinements, max_intervals, intervals, degree, tol, state_tol,
                                             path_tol, refine, verify_result, control, objective)
    sensitivities = checks.flag("sensitivities", sensitivities)
    pr = build_problem(case, objective, params, bounds)
    if pr.objective != "time" and pr.T is None:   # the model declares no default final time
        pr = with_default_final_time(pr, intervals, degree)
    elif pr.T is not None:
        check_final_time(pr, intervals, degree)
    log = SolveLog()
    best = _solved(pr, intervals, degree, control, refine, log)
    ver, converged, refinements = None, not refine, 0
    if refine and best[1].success:
        best, ver, converged, refinements = refine_meshes(pr, best, degree, tol, state_tol, path_tol,
                                                          max_refinements, max_intervals, verify_result, log)
    return _result(OptimalResult, pr, best, ver, converged, refinements, degree, tol, state_tol, path_tol,
                   refine, verify_result, sensitivities, log, t_start)


def _result(cls, pr: Problem, best: tuple, ver, converged: bool, refinements: int, degree: int, tol,
            state_tol: float, path_tol: float, refine: bool, verify_result: bool, sensitivities: bool,
            log: SolveLog, t_start: float):
    """The result of class ``cls`` from the final (transcription, solution, fractions)
    ``best``: the remaining re-simulation, the status, the sensitivities if asked for."""
    tr_f, sol_f, fracs_f = best
    if not sol_f.success:
        log.message = (f"the first solve failed ({sol_f.status}): the result is IPOPT's last "
                       "iterate, not a solution. " + log.message)
        converged = False
    ver, passed = _final_verification(pr, sol_f, ver, converged, verify_result, state_tol, path_tol, log)
    tolerances = _tolerances(tol, sol_f, refine, verify_result, state_tol, path_tol, log)
    status = result_status(sol_f.status, passed, refine, verify_result)
    derivatives = _sensitivities(pr, tr_f, sol_f, fracs_f, log) if sensitivities else None
    wall = time.perf_counter() - t_start
    return optimal_result(cls, pr, tr_f, sol_f, degree, refinements, log.iterations, wall,
                          log.solve_s, ver, status, passed and refine, tolerances, log.history,
                          log.message.strip(), derivatives)


def _sensitivities(pr: Problem, tr, sol, fracs, log: SolveLog) -> tuple[dict, dict]:
    """The sensitivities of the optimum ``sol`` and their units, from its polished
    multipliers (the polish is a solve of the history, ``polish``); where the polish fails,
    from ``sol``'s own, said in the message."""
    polished = tr.polish(pr.prob(), fracs, sol) if sol.success else None
    if polished is not None:
        log.record("polish", tr.arcs, polished)
    elif sol.success:
        log.message += ("the sensitivities are from IPOPT's multipliers at its barrier floor mu = 1e-11 "
                        "(their polish failed). ")
    else:
        log.message += "no sensitivities (NaN): the final solve failed. "
    return optimum_sensitivities(pr, tr, polished or sol, fracs), sensitivity_units(pr)


def result_status(ipopt_status: str, passed: bool, refine: bool, verify_result: bool) -> str:
    """The ``status`` of a result: ``optimal`` where IPOPT succeeded on the final mesh, the
    mesh was refined until the objective met its tolerance and the IDAS re-simulation met
    ``state_tol`` and ``path_tol``; ``unverified`` where nothing that was checked failed
    but one of the two was not asked for (``refine=False``, ``verify_result=False``);
    IPOPT's status where a check failed (``Solve_Succeeded`` when IPOPT converged but a
    tolerance was missed) or IPOPT itself did not succeed."""
    if ipopt_status != "Solve_Succeeded" or not passed:
        return ipopt_status
    return "optimal" if refine and verify_result else "unverified"


def _checked_settings(max_refinements, max_intervals, intervals, degree, tol, state_tol, path_tol, refine,
                      verify_result, control, objective) -> tuple:
    """:func:`optimize`'s solver settings checked, in this order, and ``control`` and
    ``objective`` lower-cased (the objective is checked with the problem)."""
    max_refinements = checks.integer("max_refinements", max_refinements, 0)
    # the predictive refinement of effort jumps to max_intervals at once when tol is tiny
    max_intervals = checks.integer("max_intervals", max_intervals, 2, MAX_FIRST_INTERVALS)
    # 10**6 intervals run the machine out of memory
    intervals = checks.integer("intervals", intervals, 2, MAX_FIRST_INTERVALS)
    degree = checks.integer("degree", degree, 1, 9)
    tol, state_tol, path_tol = (
        None if value is None and name == "tol" else
        checks.number(name, value, 0.0, math.inf, low_open=True, high_open=True, allowed=f"a number with {name} > 0")
        for name, value in (("tol", tol), ("state_tol", state_tol), ("path_tol", path_tol)))
    refine, verify_result = checks.flag("refine", refine), checks.flag("verify_result", verify_result)
    control = control.lower() if isinstance(control, str) else control
    objective = objective.lower() if isinstance(objective, str) else objective
    if control not in CONTROL_KINDS:
        raise ParameterError("control", f"{control!r} is not a torque representation",
                             " or ".join(CONTROL_KINDS))
    return (max_refinements, max_intervals, int(intervals), degree, tol, state_tol, path_tol, refine,
            verify_result, control, objective)


def _solved(pr: Problem, intervals: int, degree: int, control: str, refine: bool, log: SolveLog) -> tuple:
    """Steps 1-3 of the method (or the warm restart of an earlier call's arc structure):
    (transcription, solution, mesh fractions)."""
    warm_key = (pr.case, pr.option_key, pr.objective, control, intervals, degree, pr.modes)
    best = warm_structured_solve(pr, warm_key, degree, intervals, log) if refine and pr.dM_max is None else None
    if best is None:
        best = first_solve(pr, intervals, degree, CONTROL_KINDS[control], log)
        if refine and best[1].success:
            best = structured_solve(pr, best, degree, control, log)
            if pr.dM_max is None and best[1].success and not all(a.arc.spec.interior for a in best[1].arcs):
                WARM.put(warm_key, best)
    return best


def _final_verification(pr: Problem, sol, ver: dict | None, converged: bool, verify_result: bool,
                        state_tol: float, path_tol: float, log: SolveLog) -> tuple[dict, bool]:
    """The re-simulation of a solution that was not refined (or a placeholder where there
    is none); returns (verification, converged)."""
    if verify_result and ver is None and sol.success:  # (a failed solve's iterate: no replay)
        ver = verify(pr, sol)
        if "failure" in ver:
            log.message += ver["failure"] + ". "
            converged = False
        elif not verified(ver, state_tol, path_tol):  # (refine=False: nothing else was checked)
            log.message += (f"the re-simulation misses its tolerances (x_error {ver['x_error']:.2g} m, "
                            f"v_error {ver['v_error']:.2g} m/s against state_tol {state_tol:g}; path "
                            f"violation {ver['max_path_violation']:.2g} against path_tol {path_tol:g}). ")
            converged = False
    if ver is None:
        why = "verify_result=False" if not verify_result else "the solve failed"
        ver = dict(x_error=math.nan, v_error=math.nan, max_path_violation=math.nan,
                   failure=f"not re-simulated ({why})")
    return ver, converged


def _tolerances(tol, sol, refine: bool, verify_result: bool, state_tol: float, path_tol: float,
                log: SolveLog) -> dict:
    """The tolerances the result was held to (and what was not checked, in the message)."""
    tolerances = {}
    if refine:
        tolerances["tol"] = objective_tol(tol, sol)
    else:   # nothing was asked of the mesh: the result is the uniform mesh's optimum
        log.message += "uniform mesh only (refine=False): its discretisation error was not estimated. "
    if verify_result:
        tolerances.update(state_tol=state_tol, path_tol=path_tol)
    else:
        log.message += "not re-simulated (verify_result=False). "
    return tolerances
