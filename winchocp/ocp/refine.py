"""Step 4 of :func:`winchocp.optimize`: the refinement of the arc meshes until the objective
has converged and the IDAS re-simulation passes.

Each refinement doubles the meshes, or -- for ``effort`` with piecewise-constant torques --
takes the mesh predicted to meet ``tol`` / 2 by the a-posteriori error functional
(:func:`~winchocp.ocp.structure.projection_error`).  The objective's error is estimated from
the last two meshes and the expected order, or by that functional calibrated on them.
"""
from __future__ import annotations

import math

import numpy as np

from .parts import Arc, Solution
from .problem import Problem
from .solves import SolveLog, solve_nlp
from .structure import equidistributed_fractions, projection_error
from .guess import solution_guess
from .verify import verify

#: Default tolerances of the refinement (see :func:`winchocp.optimize`).
TOL = 1e-7            #: objective, relative, when no interior arc has a piecewise-constant torque
TOL_CONSTANT = 1e-5   #: objective, relative, with piecewise-constant interior arcs (O(h^2))
STATE_TOL = 1e-7
PATH_TOL = 1e-7
MAX_REFINEMENTS = 5
MAX_INTERVALS = 1600
#: A predicted mesh aims at this fraction of the objective tolerance.
SAFETY = 0.5


def expected_order(sol: Solution, degree: int, objective: str) -> int:
    """Convergence order of the objective expected from the arc kinds: with an interior
    arc, 1 for ``time``/``peak`` (bang and boundary arcs left inside interior arcs, e.g.
    with a rate bound, cost O(h)), else 2 piecewise constant and 4 piecewise linear; with
    bang and boundary arcs only, that of Radau IIA at the mesh points, 2 d - 1."""
    kinds = {a.arc.spec for a in sol.arcs}
    if any(kind.interior for kind in kinds):
        if objective != "effort":
            return 1
        return 2 if any(kind.piecewise_constant for kind in kinds) else 4
    return 2 * degree - 1


def objective_tol(tol: float | None, sol: Solution) -> float:
    """The objective's tolerance: ``tol``, else :data:`TOL_CONSTANT` with a piecewise-constant
    arc and :data:`TOL` without."""
    if tol is not None:
        return float(tol)
    return TOL_CONSTANT if any(a.arc.spec.piecewise_constant for a in sol.arcs) else TOL


def verified(ver: dict, state_tol: float, path_tol: float) -> bool:
    """Does the re-simulation meet the state and path tolerances?"""
    return (ver["x_error"] <= state_tol and ver["v_error"] <= state_tol
            and ver["max_path_violation"] <= path_tol)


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


def _error_estimate(pr: Problem, prev: Solution | None, sol: Solution, tr, degree: int, predictive: bool,
                    calib: float) -> tuple[float, float]:
    """The relative objective error of ``sol`` (infinite without a previous mesh) and the
    calibration of the error functional; returns (estimate, calibration)."""
    if prev is None:
        return math.inf, calib
    if predictive:
        return _calibrated_estimate(prev, sol, calib)
    p = expected_order(sol, degree, pr.objective)
    r = sum(a.intervals for a in tr.arcs) / sum(a.arc.intervals for a in prev.arcs)
    return abs(sol.objective - prev.objective) / (r**p - 1.0) / max(abs(sol.objective), 1e-300), calib


def _next_counts(tr, sol: Solution, tol, predictive: bool, est: float, calib: float,
                 max_intervals: int, log: SolveLog) -> np.ndarray | None:
    """Intervals per arc of the next mesh, None where ``max_intervals`` leaves no real
    refinement (said in the log)."""
    old = np.array([a.intervals for a in tr.arcs])
    if predictive and est > objective_tol(tol, sol):
        counts = _predicted_counts(sol, old, calib, SAFETY * objective_tol(tol, sol) * abs(sol.objective))
    else:
        counts = 2 * old
    if counts.sum() > max_intervals:
        counts = np.floor(counts * max_intervals / counts.sum()).astype(int)
        if counts.sum() < 1.2 * old.sum():
            log.message += f"stopped at {old.sum()} intervals (max_intervals = {max_intervals}). "
            return None
    return counts


def _refined_solve(pr: Problem, tr, sol: Solution, counts: np.ndarray, degree: int) -> tuple:
    """The solve on ``counts`` intervals per arc, interior arcs equidistributed for the
    torque of ``sol``, from ``sol``; returns (transcription, solution, fractions)."""
    arcs_n = [Arc(a.mode, int(k), a.kind) for a, k in zip(tr.arcs, counts)]
    fr_n = []
    for a_new, a_sol in zip(arcs_n, sol.arcs):
        if a_new.spec.interior:
            fr_n.append(equidistributed_fractions(a_sol, a_new.intervals))
        else:
            fr_n.append(np.full(a_new.intervals, 1.0 / a_new.intervals))
    g_n = solution_guess(sol, tr.tau)
    durs_n = [a.duration for a in sol.arcs]
    tr_n, sol_n = solve_nlp(pr, arcs_n, fr_n, g_n, durs_n, degree, warm=sol)
    return tr_n, sol_n, fr_n


def _worst(ver: dict, state_tol: float, path_tol: float) -> float:
    """The largest re-simulation error relative to its tolerance."""
    return max(ver["x_error"] / state_tol, ver["v_error"] / state_tol, ver["max_path_violation"] / path_tol)


def refine(pr: Problem, best: tuple, degree: int, tol, state_tol: float, path_tol: float,
           max_refinements: int, max_intervals: int, verify_result: bool, log: SolveLog) -> tuple:
    """Step 4: refine the arc meshes of ``best`` (transcription, solution, fractions) until
    the objective has converged and the re-simulation passes (see :func:`winchocp.optimize`).
    Returns (best, verification or None, converged, refinements)."""
    tr_c, sol_c, fr_c = best
    prev, ver = None, None
    converged, refinements = False, 0
    # effort with piecewise-constant torques: the next mesh is the one predicted to meet
    # tol (the error functional of projection_error), not the doubled one
    predictive = pr.objective == "effort" and expected_order(sol_c, degree, pr.objective) == 2
    calib, est = 1.0, math.inf
    for level in range(max_refinements + 1):
        if level > 0:
            counts = _next_counts(tr_c, sol_c, tol, predictive, est, calib, max_intervals, log)
            if counts is None:
                break
            tr_n, sol_n, fr_n = _refined_solve(pr, tr_c, sol_c, counts, degree)
            log.record(f"refinement {level}", tr_n.arcs, sol_n)
            refinements += 1
            if not sol_n.success:
                log.message += f"refinement {level} failed ({sol_n.status}); kept the previous mesh. "
                break
            prev = sol_c
            tr_c, sol_c, fr_c = tr_n, sol_n, fr_n
        est, calib = _error_estimate(pr, prev, sol_c, tr_c, degree, predictive, calib)
        log.history[-1].update(error_estimate=est)
        if est > objective_tol(tol, sol_c):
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
        if verified(ver, state_tol, path_tol):
            converged = True
            break
        if ver_prev is not None and _worst(ver, state_tol, path_tol) > 0.5 * _worst(ver_prev, state_tol, path_tol):
            log.message += ("the re-simulation errors stopped decreasing with the mesh (limited "
                            "by the integrator and the conditioning of the open-loop hoist). ")
            break
    else:
        if est <= objective_tol(tol, sol_c) and ver is not None:  # the objective converged
            log.message += (f"the re-simulation missed its tolerances after {max_refinements} "
                            f"refinements (x_error {ver['x_error']:.2g} m, v_error "
                            f"{ver['v_error']:.2g} m/s against state_tol {state_tol:g}; path "
                            f"violation {ver['max_path_violation']:.2g} against path_tol {path_tol:g}). ")
        else:
            log.message += (f"mesh tolerances not met after {max_refinements} refinements "
                            f"(objective error estimate {est:.2g}, tol {objective_tol(tol, sol_c):g}). ")
    return (tr_c, sol_c, fr_c), ver, converged, refinements
