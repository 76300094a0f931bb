"""Optimal hoisting profiles: time-optimal, minimum-effort and minimum-peak torque.

:func:`optimize` solves, for one case of the paper,

- ``time``:   min T,
- ``effort``: min integral of M^2 dt over a fixed T,
- ``peak``:   min max |M| over a fixed T,

subject to the case's DAE (S algebraic), x(0) = x0, v(0) = v0, x(T) = ``target``, v(T) = 0,
|M| <= ``Mmax``, the taut-rope path constraint S/ms >= ``taut_margin``, 0 <= x <= l and the
optional |v| <= ``v_max`` and torque-rate bound ``dM_max``.

Method (see :mod:`winchocp.collocation` for the transcription):

1. a constant torque that hoists, simulated with IDAS (:func:`winchocp.simulate.simulate`),
   gives the initial guess (stretched to T when T is fixed);
2. a first solve on a uniform mesh, one arc per model mode (case ``ex2``: ground, then
   hanging, the junction at x = l - h with free phase durations);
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
   functional sum h^3 M'^2 / 12 of the last solve (:func:`winchocp.ocp_arcs.projection_error`,
   the mesh sizes on a 2^(k/4) ladder so that re-solves reuse the cached NLPs), and the
   estimate is c times that functional on the new mesh, c fitted to the change of the
   objective between the two meshes (Richardson's extrapolation with the functional in
   place of h^2; c is 1.0-1.06 for case 1, the functional alone within 5 % of the error).

Every NLP is built once per structure and cached (:func:`winchocp.collocation.transcription`);
a cached NLP last solved for numbers within 10 % restarts IPOPT from that primal-dual
solution (a re-solve after a parameter change), and a first mesh of 200 or more intervals is
started from a 50-interval solve.

For case 1 ``time`` the structure is full torque, then the S = 0 arc (the hanging rope falls
freely); with 10 intervals per arc T is right to ~1e-9 relative.

Verification: the optimal control -- the piecewise-constant, linear or bound torque, and on
boundary arcs the feedback that holds the constraint active -- is re-simulated with IDAS
(rtol = 1e-13, atol = 1e-15, relaxed step by step to rtol 1e-10 only if IDAS fails) from the
initial state, restarted at every torque step, with the work of the torque as a third state
(see :mod:`winchocp.ocp_verify`).  The result reports ``x_error``, ``v_error`` and the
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
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping

import numpy as np

from ..caching import BoundedCache
from .transcription import transcription
from .output import _result
from .parts import Arc, ArcSolution, Solution
from .problem import (DEFAULT_MMAX, DEFAULT_T, OBJECTIVES, OCP_PARAMETERS, Problem, _setup,
                          default_T, ocp_parameters)
from .structure import (CONTROL_KINDS, INTERIOR_KINDS, _arcs_from_structure, _bang_bang_junctions,
                       _equidistributed, _simplify, _structure, _uniform, _with_final_bang,
                       _with_taut_junctions, projection_error)
from .guess import Guess, simulated_guess, solution_guess
from .verify import verify
from .. import checks
from ..errors import InfeasibleError, ParameterError

__all__ = ["DEFAULT_MMAX", "DEFAULT_T", "OBJECTIVES", "OCP_PARAMETERS", "default_T", "ocp_parameters",
           "optimize", "verify"]

#: Default tolerances of the refinement (see :func:`optimize`).
TOL = 1e-7            #: objective, relative, when no interior arc has a piecewise-constant torque
TOL_CONSTANT = 1e-5   #: objective, relative, with piecewise-constant interior arcs (O(h^2))
STATE_TOL = 1e-7
PATH_TOL = 1e-7
MAX_REFINEMENTS = 5
MAX_INTERVALS = 1600
#: largest first mesh accepted (an NLP of ~3e5 unknowns; 800 intervals take ~0.6 s)
MAX_FIRST_INTERVALS = 25_000
#: A predicted mesh aims at this fraction of the objective tolerance.
SAFETY = 0.5
#: From this many first-mesh intervals on, a uniform solve on SEQUENCE_INTERVALS starts it.
SEQUENCE_FROM = 200
SEQUENCE_INTERVALS = 50


def _solve(pr: Problem, arcs, fracs, guess: Callable | None, durations, degree, warm: Solution | None = None,
           restart: bool = True):
    """Solve the NLP of ``arcs`` for ``pr``: not at all if it was solved for the same numbers,
    else from its last solution if that is close (and ``restart``), else (or if that fails)
    from ``guess``.  ``guess=None``: no guess; the solution is None unless one of the first
    two applies."""
    tr = transcription(pr.case, pr.option_key, pr.objective, arcs, degree, pr.dM_max is not None)
    prob = pr.prob()
    if pr.objective == "peak":
        prob["peak_guess"] = (warm.peak if warm is not None and warm.peak is not None
                              else float(np.max(np.abs(guess(np.linspace(0, sum(durations), 50))[3]))))
    same = tr.same_problem(prob, fracs)
    if same is not None:  # solved before, numbers and mesh identical: no IPOPT iteration needed
        return tr, replace(same, iterations=0, solve_s=0.0)
    t0 = time.perf_counter()
    start = tr.restart_point(prob) if restart else None
    sol = tr.solve(prob, fracs, start.w, warm=start) if start is not None else None
    if guess is None and (sol is None or not sol.success):
        return tr, None
    if sol is None or not sol.success:   # no close previous solution: start from the guess
        sol = tr.solve(prob, fracs, tr.initial(guess, durations, fracs, prob))
    sol.solve_s = time.perf_counter() - t0
    return tr, sol


def _phase_split(pr: Problem, guess: Guess, intervals: int, kind: str) -> tuple[list[Arc], list[float]]:
    ends = guess.phase_ends
    starts = [0.0] + ends[:-1]
    durs = [max(e - s, 1e-3) for s, e in zip(starts, ends)]
    tot = sum(durs)
    ns = [max(5, int(round(intervals * dd / tot))) for dd in durs]
    if len(ns) > 1:
        ns[-1] = max(5, intervals - sum(ns[:-1]))
    else:
        ns = [intervals]
    return [Arc(m, n, kind) for m, n in zip(pr.modes, ns)], durs


def _order(sol: Solution, degree: int, objective: str) -> int:
    """Convergence order of the objective expected from the arc kinds: with a free torque,
    1 for ``time``/``peak`` (bang and boundary arcs left inside free arcs, e.g. with a rate
    bound, cost O(h)), else 2 piecewise constant and 4 piecewise linear; with bang and
    boundary arcs only, that of Radau IIA at the mesh points, 2 d - 1."""
    kinds = {a.arc.kind for a in sol.arcs}
    if kinds & set(INTERIOR_KINDS):
        if objective != "effort":
            return 1
        return 2 if "free" in kinds else 4
    return 2 * degree - 1


def _predicted_counts(sol: Solution, counts: np.ndarray, calib: float, target: float) -> np.ndarray:
    """Intervals per arc, all arcs scaled alike by the smallest factor 2^(k/4) >= 1.5 (a
    ladder: nearby problems get the same mesh sizes and so reuse the cached NLPs) for which
    ``calib`` times the predicted :func:`projection_error` is below ``target`` (absolute)."""
    for k in range(3, 40):
        new = np.ceil(2.0 ** (k / 4) * counts).astype(int)
        if calib * projection_error(sol, new) <= target:
            break
    return new


def _calibrated_estimate(prev: Solution, sol: Solution, calib: float) -> tuple[float, float]:
    """Relative objective error of ``sol`` from two meshes with the error model
    c * projection_error (Richardson's extrapolation with that functional in place of
    h^2): c from the change of the objective between the meshes; returns (estimate, c).
    Should c be far from 1 (the asymptotic value) the estimate falls back to the larger of
    the functional and the change itself."""
    E0, E1 = projection_error(prev), projection_error(sol)
    dJ = prev.objective - sol.objective
    scale = max(abs(sol.objective), 1e-300)
    c = dJ / (E0 - E1) if E0 > E1 else math.nan
    if 0.5 <= c <= 2.0:
        return max(c, 1.0) * E1 / scale, c
    return max(E1, abs(dJ)) / scale, calib


def _objective_tol(tol: float | None, sol: Solution) -> float:
    if tol is not None:
        return float(tol)
    return TOL_CONSTANT if any(a.arc.kind == "free" for a in sol.arcs) else TOL


def _min_time(pr: Problem, intervals: int, degree: int, refine: bool = True) -> float | None:
    """Minimum final time under the same bounds (``refine=False``: of the first, uniform
    piecewise-constant mesh, an upper estimate; solved directly, as the first solve of the
    time-optimal problem, whose checks ``pr`` has passed)."""
    if not refine:
        _tr, sol, _fr = _first_solve(replace(pr, objective="time", T=None), intervals, degree,
                                     CONTROL_KINDS["constant"], _Log())
        return sol.objective if sol.status == "Solve_Succeeded" else None  # (as status "optimal")
    extra = {k: v for k, v in (("v_max", pr.v_max), ("dM_max", pr.dM_max)) if v is not None}
    res = optimize(pr.case, "time", params=pr.model_params(target=pr.target, Mmax=pr.Mmax,
                                                            taut_margin=pr.margin, **extra),
                   intervals=intervals, degree=degree, verify_result=False, refine=refine)
    return res.T if res.status == "optimal" else None


def _check_final_time(pr: Problem, intervals: int, degree: int) -> None:
    """A fixed T must not be shorter than the minimum time (checked before the solve: an
    infeasible NLP costs IPOPT its whole iteration budget)."""
    if pr.target == pr.values["x0"] and pr.values["v0"] == 0.0:
        return
    # a coarse uniform mesh overestimates the minimum time: T above it is feasible (10
    # intervals: case 1 estimates 3.363 s for 3.334 s, at a third of the cost of 30)
    T_est = _min_time(pr, min(intervals, 10), degree, refine=False)
    if T_est is not None and pr.T >= T_est:
        return
    T_min = _min_time(pr, intervals, degree, refine=True)
    if T_min is not None and pr.T < T_min * (1 + 1e-9):
        raise InfeasibleError("T", f"T = {pr.T:g} s is shorter than the minimum hoisting time "
                              f"{T_min:.9g} s for Mmax = {pr.Mmax:g} N m and taut_margin = "
                              f"{pr.margin:g} N/kg (to target {pr.target:g} m)")


def optimize(case, objective: str = "time", params: Mapping[str, Any] | None = None,
             bounds: Mapping[str, Any] | None = None, intervals: int = 100, degree: int = 3, *,
             tol: float | None = None, state_tol: float = STATE_TOL, path_tol: float = PATH_TOL,
             refine: bool = True, max_refinements: int = MAX_REFINEMENTS,
             verify_result: bool = True, control: str = "constant",
             max_intervals: int = MAX_INTERVALS):
    """Solve an optimal hoisting problem; return :class:`~winchocp.results.OptimalResult`.

    ``case``: ``ex1`` .. ``ex4``.  ``objective``: ``time`` (min T), ``effort`` (min of the
    integral of M^2 over a fixed ``T``) or ``peak`` (min max |M| over a fixed ``T``).
    ``params``: model parameters and options (paper data by default) and the problem's
    parameters ``Mmax`` (N m, default 80), ``T`` (s, per case, :data:`DEFAULT_T`), ``target``
    (m, default l), ``taut_margin`` (N/kg, default 0), ``v_max`` (m/s) and ``dM_max``
    (N m/s; both unbounded by default); the latter may also be given in ``bounds``.
    ``objective`` and ``control`` are not case-sensitive.  ``intervals`` (2 ..
    :data:`MAX_FIRST_INTERVALS` = 25,000), ``degree`` (1 .. 9): the first, uniform Radau IIA
    mesh (``max_intervals`` bounds the refined meshes only).

    ``control``: the torque on interior arcs, ``constant`` (piecewise constant per
    interval, the default) or ``linear`` (continuous piecewise linear); bang arcs carry the
    bound, boundary arcs the torque that holds the constraint active.

    ``refine`` (default): detect the arc structure, re-solve with the switching times as
    unknowns and refine the arc meshes (doubled, or for ``effort`` with piecewise-constant
    torques to the size predicted by the error functional; interior arcs equidistributed
    for the torque's variation) until the objective has converged to ``tol`` -- a relative
    (dimensionless) error estimated from two meshes and the expected order (or the calibrated functional,
    see the module doc); default :data:`TOL` = 1e-7, or
    :data:`TOL_CONSTANT` = 1e-5 while an interior arc is piecewise constant (its objective
    converges at O(h^2)) -- and the IDAS re-simulation meets ``state_tol`` (m and m/s,
    1e-7) and ``path_tol`` (1e-7, in the units of ``max_path_violation``: N/kg for S/ms,
    N m for |M|, m/s for |v|), within ``max_refinements`` refinements and
    ``max_intervals`` intervals.  With ``dM_max`` no structure is detected (the arcs stay
    free) and only the mesh is refined.  ``verify_result=False`` skips the re-simulation.
    A fixed ``T`` is first checked against the minimum time.

    Every NLP is built once per case, option set and mesh and kept: a later call restarts
    IPOPT from its last solution when the numbers changed by less than 10 % (a re-solve), so
    its answer agrees with a fresh process's within the tolerances above, not bit for bit;
    an identical repeated call returns the identical result (no IPOPT iteration).  Such a
    re-solve with ``refine`` starts from the earlier call's arc-structured NLP, skipping the
    uniform mesh (``history`` then begins with ``warm restart``), when its solution keeps
    that arc structure; otherwise the whole method runs.  ``winchocp.clear_caches()``
    forgets them.
    """
    from ..results.optimal import OptimalResult

    t_start = time.perf_counter()
    max_refinements = checks.integer("max_refinements", max_refinements, 0)
    max_intervals = checks.integer("max_intervals", max_intervals, 2)
    # 10**6 intervals ran the machine out of memory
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
    pr = _setup(case, objective, params, bounds)
    if pr.T is not None:
        _check_final_time(pr, int(intervals), degree)
    log = _Log()
    warm_key = (pr.case, pr.option_key, pr.objective, control, int(intervals), degree, pr.modes)
    best = _warm_structured_solve(pr, warm_key, degree, int(intervals), log) if refine and pr.dM_max is None else None
    if best is None:
        best = _first_solve(pr, int(intervals), degree, CONTROL_KINDS[control], log)
        if refine and best[1].success:
            best = _structured_solve(pr, best, degree, control, log)
            if pr.dM_max is None and best[1].success and any(a.arc.kind not in INTERIOR_KINDS for a in best[1].arcs):
                _WARM.put(warm_key, best)
    ver, converged, refinements = None, not refine, 0
    if refine and best[1].success:
        best, ver, converged, refinements = _refine(pr, best, degree, tol, state_tol, path_tol,
                                                    max_refinements, max_intervals, verify_result, log)
    tr_f, sol_f, _ = best
    if not sol_f.success:
        log.message = (f"the first solve failed ({sol_f.status}): the result is IPOPT's last "
                       "iterate, not a solution. " + log.message)
        converged = False
    if verify_result and ver is None and sol_f.success:  # (a failed solve's iterate: no replay)
        ver = verify(pr, sol_f)
        if "failure" in ver:
            log.message += ver["failure"] + ". "
            converged = False
        elif not _verified(ver, state_tol, path_tol):  # (refine=False: nothing else was checked)
            log.message += (f"the re-simulation misses its tolerances (x_error {ver['x_error']:.2g} m, "
                            f"v_error {ver['v_error']:.2g} m/s against state_tol {state_tol:g}; path "
                            f"violation {ver['max_path_violation']:.2g} against path_tol {path_tol:g}). ")
            converged = False
    if ver is None:
        why = "verify_result=False" if not verify_result else "the solve failed"
        ver = dict(x_error=math.nan, v_error=math.nan, max_path_violation=math.nan,
                   failure=f"not re-simulated ({why})")
    tolerances = {}
    if refine:
        tolerances["tol"] = _objective_tol(tol, sol_f)
    else:   # nothing was asked of the mesh: the result is the uniform mesh's optimum
        log.message += "uniform mesh only (refine=False): its discretisation error was not estimated. "
    if verify_result:
        tolerances.update(state_tol=state_tol, path_tol=path_tol)
    else:
        log.message += "not re-simulated (verify_result=False). "
    wall = time.perf_counter() - t_start
    return _result(OptimalResult, pr, tr_f, sol_f, degree, refinements, log.iterations, wall,
                   log.solve_s, ver, converged, tolerances, log.history, log.message.strip())


@dataclass
class _Log:
    """What the stages of one :func:`optimize` call add up to: IPOPT's iterations and time,
    one history entry per solve, and the message."""
    iterations: int = 0
    solve_s: float = 0.0
    history: list = field(default_factory=list)
    message: str = ""

    def record(self, stage: str, mesh, sol: Solution, **extra) -> None:
        """Add one solve on ``mesh`` (its arcs) to the log."""
        self.iterations += sol.iterations
        self.solve_s += sol.solve_s
        self.history.append(dict(stage=stage, intervals=sum(a.intervals for a in mesh),
                                 objective=sol.objective, status=sol.status,
                                 iterations=sol.iterations, ipopt_s=sol.solve_s, **extra))


#: the arc-structured solve of recent calls, by case, options, objective, control, first
#: mesh and phases: a call whose numbers are close to one of them starts there
_WARM = BoundedCache("warm-start structures", 32)


def _warm_structured_solve(pr: Problem, key: tuple, degree: int, intervals: int, log: _Log) -> tuple | None:
    """Steps 1-3 at once for a re-solve: the arc-structured NLP of an earlier call whose
    numbers differ by at most 10 % (:data:`~winchocp.collocation.RESTART_CHANGE`), restarted
    from its solution.  Kept only if it succeeds and its solution shows the same arc
    structure (else None: the full method runs, from the uniform mesh).  This skips the
    uniform solve, which took 2/3 of a time-optimal re-solve of case 1."""
    entry = _WARM.get(key)
    if entry is None:
        return None
    tr0, sol0, fracs0 = entry
    if tr0.restart_point(pr.prob()) is None:
        return None
    arcs = [a.arc for a in sol0.arcs]
    tr, sol = _solve(pr, arcs, fracs0, solution_guess(sol0, tr0.tau), [a.duration for a in sol0.arcs], degree,
                     warm=sol0)
    if not sol.success:
        return None
    struct = _simplify(_structure(pr, sol, degree))
    same = [(a.mode, "free" if a.kind in INTERIOR_KINDS else a.kind) for a in arcs]
    if struct is None or [(m, k) for m, k, *_ in struct] != same:
        return None  # the structure moved with the numbers: read it afresh
    # a bang or boundary arc keeps its kind by construction: one that shrank below a tenth of
    # a first-mesh interval is vanishing (v_max 12.6 -> 13.5 for case 1 kept a 5 us speed
    # arc at v = 12.89 m/s; a review), and the full method decides
    T = sum(a.duration for a in sol.arcs)
    if any(a.arc.kind not in INTERIOR_KINDS and a.duration < 0.1 * T / intervals for a in sol.arcs):
        return None
    log.record("warm restart", arcs, sol, first_intervals=intervals, arcs=[(a.kind, a.mode) for a in arcs])
    _WARM.put(key, (tr, sol, fracs0))
    return tr, sol, fracs0


def _first_solve(pr: Problem, intervals: int, degree: int, kind: str, log: _Log) -> tuple:
    """Steps 1 and 2 of the method: the simulated guess and the solve on the uniform mesh;
    returns (transcription, solution, mesh fractions).  With one phase the uniform mesh does
    not depend on the guess, and a close re-solve restarts from the NLP's last solution
    without simulating one (the simulations were a fifth of an ``effort`` re-solve; the
    ``peak`` NLP takes a scale from its guess, and always gets one)."""
    tried, tried_s = len(pr.modes) == 1 and pr.objective != "peak", 0.0
    if tried:
        t0 = time.perf_counter()
        arcs = [Arc(pr.modes[0], intervals, kind)]
        fracs = _uniform(arcs)
        tr, sol = _solve(pr, arcs, fracs, None, None, degree)
        if sol is not None:
            log.record("uniform", arcs, sol)
            return tr, sol, fracs
        tried_s = time.perf_counter() - t0  # a failed restart: not again below (a review)
    guess = simulated_guess(pr)
    arcs, durs = _phase_split(pr, guess, intervals, kind)
    fracs = _uniform(arcs)
    fine = transcription(pr.case, pr.option_key, pr.objective, arcs, degree, pr.dM_max is not None)
    if intervals >= SEQUENCE_FROM and fine.restart_point(pr.prob()) is None:
        # grid sequencing: a coarse uniform solve starts the fine one (IPOPT's iterations
        # then stay nearly flat in the mesh size); not needed where the fine NLP restarts
        arcs_c, durs_c = _phase_split(pr, guess, SEQUENCE_INTERVALS, kind)
        tr_c, sol_c = _solve(pr, arcs_c, _uniform(arcs_c), guess, durs_c, degree)
        log.record("coarse", arcs_c, sol_c)
        if sol_c.success and len(arcs_c) == len(arcs):
            guess, durs = solution_guess(sol_c, tr_c.tau), [a.duration for a in sol_c.arcs]
    tr, sol = _solve(pr, arcs, fracs, guess, durs, degree, restart=not tried)
    sol.solve_s += tried_s
    log.record("uniform", arcs, sol)
    if not sol.success:
        _explain_failure(pr, sol, intervals, degree, log)
    return tr, sol, fracs


def _structured_solve(pr: Problem, first: tuple, degree: int, control: str, log: _Log) -> tuple:
    """Step 3: the re-solve with the arc structure read from the first solution, switching
    times free.  Returns the best (transcription, solution, fractions) so far."""
    tr, sol, _ = first
    struct = _simplify(_structure(pr, sol, degree)) if pr.dM_max is None else None
    if struct is None or all(kind == "free" for _m, kind, *_ in struct):
        return first
    arcs2 = _arcs_from_structure(struct, control)
    durs2 = [t1 - t0 for _m, _k, t0, t1, _n in struct]
    fracs2 = _uniform(arcs2)
    g2 = solution_guess(sol, tr.tau)
    # free arcs: mesh equidistributed for the torque variation of the first solve
    for i, (mode, kind, t0, t1, n) in enumerate(struct):
        if kind == "free":
            fracs2[i] = _free_fracs_from(sol, t0, t1, arcs2[i].intervals)
    tr2, sol2 = _solve(pr, arcs2, fracs2, g2, durs2, degree, warm=sol)
    log.record("structured", arcs2, sol2, arcs=[(a.kind, a.mode) for a in arcs2])
    retries = []
    if _bang_bang_junctions(struct):
        # a bang-bang switch may hide a short S = 0 arc (braking harder than the hanging
        # rope can follow)
        retries.append(_with_taut_junctions(struct))
    if struct[-1][1] == "taut":
        # the torque that holds S/ms = margin may leave its bound at the very end (near
        # x = l), in a bang arc shorter than an interval of the first mesh
        up = pr.target > pr.values["x0"] or (pr.target == pr.values["x0"] and pr.values["v0"] < 0)
        retries.append(_with_final_bang(struct, "lower" if up else "upper"))  # braking the final approach
    for struct3 in retries:
        if sol2.success:
            break
        arcs3 = _arcs_from_structure(struct3, control)
        fracs3 = _uniform(arcs3)
        tr3, sol3 = _solve(pr, arcs3, fracs3, g2, [t1 - t0 for _m, _k, t0, t1, _n in struct3],
                           degree, warm=sol)
        log.record("structured", arcs3, sol3, arcs=[(a.kind, a.mode) for a in arcs3])
        if sol3.success:
            arcs2, tr2, sol2, fracs2 = arcs3, tr3, sol3, fracs3
    if sol2.success and pr.objective == "time" and any(a.kind in INTERIOR_KINDS for a in arcs2):
        # a short arc the first mesh could not resolve (the acceleration to v_max, say) is a
        # free arc of its own now, on its own mesh: read the structure once more
        better = _restructured(pr, tr2, sol2, degree, control, log)
        if better is not None:
            return better
    if sol2.success:
        return tr2, sol2, fracs2
    log.message += (f"the structured re-solve ({'-'.join(a.kind for a in arcs2)}) failed "
                    f"({sol2.status}); the first mesh was refined instead. ")
    return first


def _restructured(pr: Problem, tr, sol: Solution, degree: int, control: str, log: _Log) -> tuple | None:
    """The re-solve with the structure read from a structured solution, if it has fewer free
    arcs and succeeds; else None."""
    struct = _simplify(_structure(pr, sol, degree))
    if sum(kind == "free" for _m, kind, *_ in struct) >= sum(a.arc.kind in INTERIOR_KINDS for a in sol.arcs):
        return None
    arcs = _arcs_from_structure(struct, control)
    fracs = _uniform(arcs)
    for i, (mode, kind, t0, t1, n) in enumerate(struct):
        if kind == "free":
            fracs[i] = _free_fracs_from(sol, t0, t1, arcs[i].intervals)
    tr2, sol2 = _solve(pr, arcs, fracs, solution_guess(sol, tr.tau), [t1 - t0 for _m, _k, t0, t1, _n in struct],
                       degree, warm=sol)
    log.record("structured", arcs, sol2, arcs=[(a.kind, a.mode) for a in arcs])
    return (tr2, sol2, fracs) if sol2.success else None


def _refine(pr: Problem, best: tuple, degree: int, tol, state_tol: float, path_tol: float,
            max_refinements: int, max_intervals: int, verify_result: bool, log: _Log) -> tuple:
    """Step 4: refine the arc meshes of ``best`` until the objective has converged and the
    re-simulation passes (see :func:`optimize`).  Returns (best, verification or None,
    converged, refinements)."""
    tr_c, sol_c, fr_c = best
    prev, ver = None, None
    converged, refinements = False, 0
    # effort with piecewise-constant torques: the next mesh is the one predicted to meet
    # tol (the error functional of projection_error), not the doubled one
    predictive = pr.objective == "effort" and _order(sol_c, degree, pr.objective) == 2
    calib, est = 1.0, math.inf
    for level in range(max_refinements + 1):
        if level > 0:
            old = np.array([a.intervals for a in tr_c.arcs])
            if predictive and est > _objective_tol(tol, sol_c):
                counts = _predicted_counts(sol_c, old, calib,
                                           SAFETY * _objective_tol(tol, sol_c) * abs(sol_c.objective))
            else:
                counts = 2 * old
            if counts.sum() > max_intervals:
                counts = np.floor(counts * max_intervals / counts.sum()).astype(int)
                if counts.sum() < 1.2 * old.sum():
                    log.message += f"stopped at {old.sum()} intervals (max_intervals = {max_intervals}). "
                    break
            arcs_n = [Arc(a.mode, int(k), a.kind) for a, k in zip(tr_c.arcs, counts)]
            fr_n = []
            for a_new, a_sol in zip(arcs_n, sol_c.arcs):
                if a_new.kind in INTERIOR_KINDS:
                    fr_n.append(_equidistributed(a_sol, a_new.intervals))
                else:
                    fr_n.append(np.full(a_new.intervals, 1.0 / a_new.intervals))
            g_n = solution_guess(sol_c, tr_c.tau)
            durs_n = [a.duration for a in sol_c.arcs]
            tr_n, sol_n = _solve(pr, arcs_n, fr_n, g_n, durs_n, degree, warm=sol_c)
            log.record(f"refinement {level}", arcs_n, sol_n)
            refinements += 1
            if not sol_n.success:
                log.message += f"refinement {level} failed ({sol_n.status}); kept the previous mesh. "
                break
            prev = sol_c
            tr_c, sol_c, fr_c = tr_n, sol_n, fr_n
        est = math.inf
        if prev is not None and predictive:
            est, calib = _calibrated_estimate(prev, sol_c, calib)
        elif prev is not None:
            p = _order(sol_c, degree, pr.objective)
            r = sum(a.intervals for a in tr_c.arcs) / sum(a.arc.intervals for a in prev.arcs)
            est = abs(sol_c.objective - prev.objective) / (r**p - 1.0) / max(abs(sol_c.objective), 1e-300)
        log.history[-1].update(error_estimate=est)
        if est > _objective_tol(tol, sol_c):
            continue
        # the objective has converged: check the states and path by re-simulation
        if not verify_result:
            converged = True
            break
        ver_prev, ver = ver, verify(pr, sol_c)
        log.history[-1].update(verification=ver)
        if "failure" in ver:
            log.message += ver["failure"] + ". "
            break
        if _verified(ver, state_tol, path_tol):
            converged = True
            break
        worst = max(ver["x_error"] / state_tol, ver["v_error"] / state_tol,
                    ver["max_path_violation"] / path_tol)
        if ver_prev is not None:
            worst_prev = max(ver_prev["x_error"] / state_tol, ver_prev["v_error"] / state_tol,
                             ver_prev["max_path_violation"] / path_tol)
            if worst > 0.5 * worst_prev:
                log.message += ("the re-simulation errors stopped decreasing with the mesh (limited "
                                "by the integrator and the conditioning of the open-loop hoist). ")
                break
    else:
        if est <= _objective_tol(tol, sol_c) and ver is not None:  # the objective converged
            log.message += (f"the re-simulation missed its tolerances after {max_refinements} "
                            f"refinements (x_error {ver['x_error']:.2g} m, v_error "
                            f"{ver['v_error']:.2g} m/s against state_tol {state_tol:g}; path "
                            f"violation {ver['max_path_violation']:.2g} against path_tol {path_tol:g}). ")
        else:
            log.message += (f"mesh tolerances not met after {max_refinements} refinements "
                            f"(objective error estimate {est:.2g}, tol {_objective_tol(tol, sol_c):g}). ")
    return (tr_c, sol_c, fr_c), ver, converged, refinements


def _verified(ver: dict, state_tol: float, path_tol: float) -> bool:
    """Does the re-simulation meet the state and path tolerances?"""
    return (ver["x_error"] <= state_tol and ver["v_error"] <= state_tol
            and ver["max_path_violation"] <= path_tol)


def _free_fracs_from(sol: Solution, t0: float, t1: float, n: int) -> np.ndarray:
    """Equidistributed fractions for a free arc [t0, t1] from the torque of ``sol``."""
    for a in sol.arcs:
        if a.t0 - 1e-12 <= t0 and t1 <= a.t_end + 1e-12:
            b = a.breaks
            k0 = int(np.searchsorted(b, t0, side="right") - 1)
            k1 = int(np.searchsorted(b, t1, side="left"))
            k0, k1 = max(k0, 0), min(max(k1, k0 + 1), a.n)
            if k1 - k0 >= 3:
                sub = ArcSolution(arc=Arc(a.arc.mode, k1 - k0, a.arc.kind), t0=float(b[k0]),
                                  duration=float(b[k1] - b[k0]),
                                  frac=np.diff(b[k0:k1 + 1]) / (b[k1] - b[k0]),
                                  X=a.X, S=a.S[k0:k1], M=a.M[k0:k1], taut=a.taut[k0:k1])
                return _equidistributed(sub, n)
    return np.full(n, 1.0 / n)


def _explain_failure(pr: Problem, sol: Solution, intervals: int, degree: int, log: "_Log") -> None:
    """Turn an IPOPT failure of the first solve into an explanation where one is known.

    A fixed T at or above the minimum time (checked before) may still be below the minimum
    time the first, uniform mesh can reach (case 1: 3.3366 s at 100 intervals, 3.3345 s
    on the detected arcs): that is said, with both numbers, rather than blamed on Mmax."""
    if sol.status not in ("Infeasible_Problem_Detected", "Local_Infeasibility", "Restoration_Failed"):
        return
    if pr.T is not None:
        T_mesh = _min_time(pr, intervals, degree, refine=False)
        T_min = _min_time(pr, intervals, degree, refine=True) if T_mesh is None or pr.T < T_mesh else None
        if T_min is not None:  # (None: the minimum time itself was not found; nothing known)
            reach = "cannot reach the target at all" if T_mesh is None else f"needs T >= {T_mesh:.9g} s"
            raise InfeasibleError("T", f"T = {pr.T:g} s is feasible (the minimum time is {T_min:.9g} s) "
                                  f"but too close to it for the first, uniform mesh of {intervals} "
                                  f"intervals, which {reach}: give a longer T or more intervals")
    # no check proved the request infeasible: IPOPT's verdict is local, from the simulated
    # guess, and the request may be feasible but hard (taut_margin = 9.8 N/kg leaves case 1
    # 0.01 m/s^2 of braking: T* = 63.3 s, yet IPOPT declared it infeasible) -- so it is not
    # raised as bad input; the failed solve is returned with its status and this message
    log.message += (f"IPOPT found no feasible point ({sol.status}) from the simulated initial "
                    "guess, and none of the feasibility checks (holding torque, reach, target, "
                    "bounds) rules the request out: it may be feasible but hard for this start. ")
