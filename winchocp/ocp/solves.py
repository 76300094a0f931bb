"""The solves of :func:`winchocp.optimize` before the mesh refinement: the first solve on a
uniform mesh (steps 1 and 2 of the method), the re-solve on the detected arc structure
(step 3), the restart of an earlier call's arc structure, and the minimum-time solves that
check or supply a fixed final time.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from ..caching import BoundedCache
from ..errors import InfeasibleError, ParameterError
from .arcs import CONTROL_KINDS
from .guess import Guess, simulated_guess, solution_guess
from .parts import Arc, Solution
from .problem import Problem
from .structure import (INTERIOR, arcs_from_structure, detect_structure, fractions_from_torque,
                        has_bang_bang_junction, simplify_structure, uniform_fractions, with_final_bang,
                        with_taut_junctions)
from .transcription import transcription

#: From this many first-mesh intervals on, a uniform solve on SEQUENCE_INTERVALS starts it.
SEQUENCE_FROM = 200
SEQUENCE_INTERVALS = 50


@dataclass
class SolveLog:
    """What the stages of one :func:`winchocp.optimize` call add up to: IPOPT's iterations
    and time (s), one history entry per solve, and the message."""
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


def solve_nlp(pr: Problem, arcs, fracs, guess: Callable | None, durations, degree,
              warm: Solution | None = None, restart: bool = True):
    """Solve the NLP of ``arcs`` for ``pr``: not at all if it was solved for the same numbers,
    else from its last solution if that is close (and ``restart``), else (or if that fails)
    from ``guess``.  ``guess=None``: no guess; the solution is None unless one of the first
    two applies.  Returns (transcription, solution)."""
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


def phase_split(pr: Problem, guess: Guess, intervals: int, kind: str) -> tuple[list[Arc], list[float]]:
    """One arc of ``kind`` per mode phase of the guess, the ``intervals`` shared in proportion
    to the phases' durations (at least 5 each); returns (arcs, durations in s)."""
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


# ---------------------------------------------------------------------------------------
# steps 1 and 2: the first, uniform mesh
# ---------------------------------------------------------------------------------------
def first_solve(pr: Problem, intervals: int, degree: int, kind: str, log: SolveLog) -> tuple:
    """Steps 1 and 2 of the method: the simulated guess and the solve on the uniform mesh;
    returns (transcription, solution, mesh fractions).  With one phase the uniform mesh does
    not depend on the guess, and a close re-solve restarts from the NLP's last solution
    without simulating one (the simulations take a fifth of an ``effort`` re-solve; the
    ``peak`` NLP takes a scale from its guess, and always gets one)."""
    tried, tried_s = len(pr.modes) == 1 and pr.objective != "peak", 0.0
    if tried:
        t0 = time.perf_counter()
        arcs = [Arc(pr.modes[0], intervals, kind)]
        fracs = uniform_fractions(arcs)
        tr, sol = solve_nlp(pr, arcs, fracs, None, None, degree)
        if sol is not None:
            log.record("uniform", arcs, sol)
            return tr, sol, fracs
        tried_s = time.perf_counter() - t0  # a failed restart: not tried again below
    guess = simulated_guess(pr)
    arcs, durs = phase_split(pr, guess, intervals, kind)
    fracs = uniform_fractions(arcs)
    fine = transcription(pr.case, pr.option_key, pr.objective, arcs, degree, pr.dM_max is not None)
    if intervals >= SEQUENCE_FROM and fine.restart_point(pr.prob()) is None:
        # grid sequencing: a coarse uniform solve starts the fine one (IPOPT's iterations
        # then stay nearly flat in the mesh size); not needed where the fine NLP restarts
        arcs_c, durs_c = phase_split(pr, guess, SEQUENCE_INTERVALS, kind)
        tr_c, sol_c = solve_nlp(pr, arcs_c, uniform_fractions(arcs_c), guess, durs_c, degree)
        log.record("coarse", arcs_c, sol_c)
        if sol_c.success and len(arcs_c) == len(arcs):
            guess, durs = solution_guess(sol_c, tr_c.tau), [a.duration for a in sol_c.arcs]
    tr, sol = solve_nlp(pr, arcs, fracs, guess, durs, degree, restart=not tried)
    sol.solve_s += tried_s
    log.record("uniform", arcs, sol)
    if not sol.success:
        explain_failure(pr, sol, intervals, degree, log)
    return tr, sol, fracs


def explain_failure(pr: Problem, sol: Solution, intervals: int, degree: int, log: SolveLog) -> None:
    """Turn an IPOPT failure of the first solve into an explanation where one is known.

    A fixed T at or above the minimum time (checked before) may still be below the minimum
    time the first, uniform mesh can reach (case 1: 3.3366 s at 100 intervals, 3.3345 s
    on the detected arcs): that is said, with both numbers, rather than blamed on Mmax."""
    if sol.status not in ("Infeasible_Problem_Detected", "Local_Infeasibility", "Restoration_Failed"):
        return
    if pr.T is not None:
        T_mesh = min_time(pr, intervals, degree, refine=False)
        T_min = min_time(pr, intervals, degree, refine=True) if T_mesh is None or pr.T < T_mesh else None
        if T_min is not None:  # (None: the minimum time itself was not found; nothing known)
            reach = "cannot reach the target at all" if T_mesh is None else f"needs T >= {T_mesh:.9g} s"
            raise InfeasibleError("T", f"T = {pr.T:g} s is feasible (the minimum time is {T_min:.9g} s) "
                                  f"but too close to it for the first, uniform mesh of {intervals} "
                                  f"intervals, which {reach}: give a longer T or more intervals")
    # no check proved the request infeasible: IPOPT's verdict is local, from the simulated
    # guess, and the request may be feasible but hard (taut_margin = 9.8 N/kg leaves case 1
    # 0.01 m/s^2 of braking: T* = 63.3 s, yet IPOPT declares it infeasible) -- so it is not
    # raised as bad input; the failed solve is returned with its status and this message
    log.message += (f"IPOPT found no feasible point ({sol.status}) from the simulated initial "
                    "guess, and none of the feasibility checks (holding torque, reach, target, "
                    "bounds) rules the request out: it may be feasible but hard for this start. ")


# ---------------------------------------------------------------------------------------
# step 3: the arc structure
# ---------------------------------------------------------------------------------------
def _structured(pr: Problem, struct, control: str, guess, sol: Solution, degree: int, log: SolveLog,
                interior_meshes: bool) -> tuple:
    """The solve on the arcs of ``struct`` from ``guess``, restarting IPOPT's multipliers
    from ``sol``; ``interior_meshes``: interior arcs on meshes equidistributed for the
    torque of ``sol`` (else uniform).  Returns (transcription, solution, fractions)."""
    arcs = arcs_from_structure(struct, control)
    fracs = uniform_fractions(arcs)
    if interior_meshes:
        for i, (mode, kind, t0, t1, n) in enumerate(struct):
            if kind == INTERIOR:
                fracs[i] = fractions_from_torque(sol, t0, t1, arcs[i].intervals)
    tr, sol_s = solve_nlp(pr, arcs, fracs, guess, [t1 - t0 for _m, _k, t0, t1, _n in struct], degree, warm=sol)
    log.record("structured", arcs, sol_s, arcs=[(a.kind, a.mode) for a in arcs])
    return tr, sol_s, fracs


def _alternative_structures(pr: Problem, struct) -> list:
    """Structures to try when the one read from the first solve fails."""
    retries = []
    if has_bang_bang_junction(struct):
        # a bang-bang switch may hide a short S = 0 arc (braking harder than the hanging
        # rope can follow)
        retries.append(with_taut_junctions(struct))
    if struct[-1][1] == "taut":
        # the torque that holds S/ms = margin may leave its bound at the very end (near
        # x = l), in a bang arc shorter than an interval of the first mesh
        up = pr.target > pr.values["x0"] or (pr.target == pr.values["x0"] and pr.values["v0"] < 0)
        retries.append(with_final_bang(struct, "lower" if up else "upper"))  # braking the final approach
    return retries


def structured_solve(pr: Problem, first: tuple, degree: int, control: str, log: SolveLog) -> tuple:
    """Step 3: the re-solve with the arc structure read from the first solution, switching
    times free.  Returns the best (transcription, solution, fractions) so far."""
    tr, sol, _ = first
    struct = simplify_structure(detect_structure(pr, sol, degree)) if pr.dM_max is None else None
    if struct is None or all(kind == INTERIOR for _m, kind, *_ in struct):
        return first
    guess = solution_guess(sol, tr.tau)
    # interior arcs: mesh equidistributed for the torque variation of the first solve
    best = _structured(pr, struct, control, guess, sol, degree, log, interior_meshes=True)
    for struct3 in _alternative_structures(pr, struct):
        if best[1].success:
            break
        retry = _structured(pr, struct3, control, guess, sol, degree, log, interior_meshes=False)
        if retry[1].success:
            best = retry
    tr2, sol2, _fracs2 = best
    if sol2.success and pr.objective == "time" and any(a.arc.spec.interior for a in sol2.arcs):
        # a short arc the first mesh could not resolve (the acceleration to v_max, say) is a
        # free arc of its own in the structured solve, on its own mesh: read the structure again
        better = restructured_solve(pr, tr2, sol2, degree, control, log)
        if better is not None:
            return better
    if sol2.success:
        return best
    log.message += (f"the structured re-solve ({'-'.join(a.kind for a in tr2.arcs)}) failed "
                    f"({sol2.status}); the first mesh was refined instead. ")
    return first


def restructured_solve(pr: Problem, tr, sol: Solution, degree: int, control: str, log: SolveLog) -> tuple | None:
    """The re-solve with the structure read from a structured solution, if it has fewer
    interior arcs and succeeds; else None."""
    struct = simplify_structure(detect_structure(pr, sol, degree))
    if sum(kind == INTERIOR for _m, kind, *_ in struct) >= sum(a.arc.spec.interior for a in sol.arcs):
        return None
    out = _structured(pr, struct, control, solution_guess(sol, tr.tau), sol, degree, log, interior_meshes=True)
    return out if out[1].success else None


#: the arc-structured solve of recent calls, by case, options, objective, control, first
#: mesh and phases: a call whose numbers are close to one of them starts there
WARM = BoundedCache("warm-start structures", 32)


def warm_structured_solve(pr: Problem, key: tuple, degree: int, intervals: int, log: SolveLog) -> tuple | None:
    """Steps 1-3 at once for a re-solve: the arc-structured NLP of an earlier call whose
    numbers differ by at most 10 % (:data:`~winchocp.ocp.restart.RESTART_CHANGE`), restarted
    from its solution.  Kept only if it succeeds and its solution shows the same arc
    structure (else None: the full method runs, from the uniform mesh).  This skips the
    uniform solve, which takes 2/3 of a time-optimal re-solve of case 1."""
    entry = WARM.get(key)
    if entry is None:
        return None
    tr0, sol0, fracs0 = entry
    if tr0.restart_point(pr.prob()) is None:
        return None
    arcs = [a.arc for a in sol0.arcs]
    tr, sol = solve_nlp(pr, arcs, fracs0, solution_guess(sol0, tr0.tau), [a.duration for a in sol0.arcs],
                        degree, warm=sol0)
    if not sol.success:
        return None
    struct = simplify_structure(detect_structure(pr, sol, degree))
    same = [(a.mode, INTERIOR if a.spec.interior else a.kind) for a in arcs]
    if struct is None or [(m, k) for m, k, *_ in struct] != same:
        return None  # the structure moved with the numbers: read it afresh
    # a bang or boundary arc keeps its kind by construction: one that shrank below a tenth of
    # a first-mesh interval is vanishing (v_max 12.6 -> 13.5 for case 1 keeps a 5 us speed
    # arc at v = 12.89 m/s), and the full method decides
    T = sum(a.duration for a in sol.arcs)
    if any(not a.arc.spec.interior and a.duration < 0.1 * T / intervals for a in sol.arcs):
        return None
    log.record("warm restart", arcs, sol, first_intervals=intervals, arcs=[(a.kind, a.mode) for a in arcs])
    WARM.put(key, (tr, sol, fracs0))
    return tr, sol, fracs0


# ---------------------------------------------------------------------------------------
# the minimum time: a check of a fixed T, and a default T
# ---------------------------------------------------------------------------------------
def min_time(pr: Problem, intervals: int, degree: int, refine: bool = True) -> float | None:
    """Minimum final time (s) under the same bounds (``refine=False``: of the first, uniform
    piecewise-constant mesh, an upper estimate; solved directly, as the first solve of the
    time-optimal problem, whose checks ``pr`` has passed); None if it was not found."""
    if not refine:
        _tr, sol, _fr = first_solve(replace(pr, objective="time", T=None), intervals, degree,
                                    CONTROL_KINDS["constant"], SolveLog())
        return sol.objective if sol.status == "Solve_Succeeded" else None  # (as status "optimal")
    from .driver import optimize   # (the driver calls this module: imported when needed)

    extra = {k: v for k, v in (("v_max", pr.v_max), ("dM_max", pr.dM_max)) if v is not None}
    res = optimize(pr.case, "time", params=pr.model_params(target=pr.target, Mmax=pr.Mmax,
                                                            taut_margin=pr.margin, **extra),
                   intervals=intervals, degree=degree, verify_result=False, refine=refine)
    return res.T if res.status == "unverified" else None   # refined, not re-simulated: nothing failed


def check_final_time(pr: Problem, intervals: int, degree: int) -> None:
    """A fixed T must not be shorter than the minimum time (checked before the solve: an
    infeasible NLP costs IPOPT its whole iteration budget)."""
    if pr.target == pr.values["x0"] and pr.values["v0"] == 0.0:
        return
    # a coarse uniform mesh overestimates the minimum time: T above it is feasible (10
    # intervals: case 1 estimates 3.363 s for 3.334 s, at a third of the cost of 30)
    T_est = min_time(pr, min(intervals, 10), degree, refine=False)
    if T_est is not None and pr.T >= T_est:
        return
    T_min = min_time(pr, intervals, degree, refine=True)
    if T_min is not None and pr.T < T_min * (1 + 1e-9):
        raise InfeasibleError("T", f"T = {pr.T:g} s is shorter than the minimum hoisting time "
                              f"{T_min:.9g} s for Mmax = {pr.Mmax:g} N m and taut_margin = "
                              f"{pr.margin:g} N/kg (to target {pr.target:g} m)")


def with_default_final_time(pr: Problem, intervals: int, degree: int) -> Problem:
    """``pr`` with T twice its minimum hoisting time, for a model that declares no default
    final time (:attr:`~winchocp.models.Model.ocp_T` None)."""
    why = f"case {pr.case} declares no default final time (ocp_T)"
    if pr.target == pr.values["x0"] and pr.values["v0"] == 0.0:
        raise ParameterError("T", f"{why}, and with target = x0 and v0 = 0 there is no hoist to "
                             "time it by", "a finite number > 0 s")
    T_min = min_time(pr, intervals, degree, refine=True)
    if T_min is None:
        raise ParameterError("T", f"{why}, and the minimum hoisting time, whose double it would be, "
                             "was not found", "a finite number > 0 s")
    return pr.with_final_time(2.0 * T_min)
