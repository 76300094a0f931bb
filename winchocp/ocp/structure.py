"""Arc structure of an optimal hoist and the meshes of its arcs.

From a first solve on a uniform mesh, every collocation interval is labelled with the name
of an arc kind (:mod:`winchocp.ocp.arcs`) -- torque at its upper or lower bound, a boundary
arc of the taut-rope constraint (S/ms = taut_margin) or of the speed bound, or interior
(``free``) -- and runs of equal labels become arcs whose durations are then decision
variables.  A structure is a list of ``(mode, label, t_start, t_end, intervals)``.
Interior arcs get meshes equidistributed for the torque's variation.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence

import numpy as np

from .arcs import CONTROL_KINDS, ConstantTorque, arc_kind
from .parts import Arc, ArcSolution, Solution

if TYPE_CHECKING:
    from .problem import Problem

#: Collocation intervals of each bang or boundary arc after the structure is detected.
ARC_INTERVALS = 10
#: the label of an interior interval (structure detection reads no finer distinction)
INTERIOR = ConstantTorque.name


# ---------------------------------------------------------------------------------------
# arc structure
# ---------------------------------------------------------------------------------------
def interval_labels(pr: Problem, a: ArcSolution, Mb: float, d: int) -> list[str]:
    """Per interval of arc ``a``: ``upper``/``lower`` (torque at its bound ``Mb``, N m),
    ``taut``, ``speed`` (the constraint active at a node) or ``free`` (interior); an arc of
    another than an interior kind is labelled with its kind."""
    if not a.arc.spec.interior:
        return [a.arc.kind] * a.n
    tol_M = 1e-5 * max(Mb, 1.0)
    tol_taut = 1e-6
    v_nodes = np.abs(a.node_states(d)[1])
    out = []
    for k in range(a.n):
        M_lo, M_hi = min(a.M[k, 0], a.M[k, -1]), max(a.M[k, 0], a.M[k, -1])
        if M_lo >= Mb - tol_M:
            out.append("upper")
        elif M_hi <= -Mb + tol_M:
            out.append("lower")
        elif a.taut[k].min() - pr.margin <= tol_taut:
            out.append("taut")
        elif (pr.v_max is not None and v_nodes[k].max() >= pr.v_max * (1 - 1e-7)
              and v_nodes[k].min() >= 0.5 * pr.v_max):
            # the bound reached at a node; an interval that also holds much of the way to it
            # (from rest at the start, to rest at the end) holds a junction instead
            out.append("speed")
        else:
            out.append(INTERIOR)
    return out


def detect_structure(pr: Problem, sol: Solution, d: int) -> list[tuple[int, str, float, float, int]]:
    """Arcs ``(mode, label, t_start, t_end, first-solve intervals)`` read from a solution."""
    Mb = pr.bound_torque(sol)
    out = []
    for ia, a in enumerate(sol.arcs):
        runs = _runs(interval_labels(pr, a, Mb, d), first=ia == 0, last=ia == len(sol.arcs) - 1)
        b = a.breaks

        def time_at(k: float) -> float:
            k0 = int(math.floor(k))
            if k0 >= a.n:
                return float(b[-1])
            return float(b[k0] + (k - k0) * (b[k0 + 1] - b[k0]))

        for lab, k0, k1 in runs:
            out.append((a.arc.mode, lab, time_at(k0), time_at(k1), max(1, int(round(k1 - k0)))))
    return out


def _runs(labels: list[str], first: bool, last: bool) -> list[list]:
    """Runs ``[label, k0, k1)`` of equal interval labels, with the intervals that hold a
    switch given to their neighbours (``first``/``last``: the arc starts / ends the hoist)."""
    runs = []    # [label, k0, k1)
    for k, lab in enumerate(labels):
        if runs and runs[-1][0] == lab:
            runs[-1][2] = k + 1
        else:
            runs.append([lab, k, k + 1])
    changed = True
    while changed and len(runs) > 1:
        changed = False
        for i, (lab, k0, k1) in enumerate(runs):
            short = k1 - k0 <= 2
            left = runs[i - 1][0] if i > 0 else None
            right = runs[i + 1][0] if i + 1 < len(runs) else None
            # a short interior run between constrained arcs (or at an end of the arc,
            # next to one) is the interval holding the switch
            absorb = (short and lab == INTERIOR and (left, right) != (None, None)
                      and INTERIOR not in (left, right))
            # ... except where the hoist starts or ends: it cannot start or end on a
            # speed arc (|v| = v_max against the rest at T), so the short run there is
            # an arc of its own (the acceleration or the braking, resolved by its mesh)
            if i == 0 and first and right == "speed" or i == len(runs) - 1 and last and left == "speed":
                absorb = False
            # an isolated touch of a constraint inside an interior arc
            touch = k1 - k0 == 1 and lab != INTERIOR and left == INTERIOR and right == INTERIOR
            if touch:
                runs[i][0] = INTERIOR
                changed = True
            elif absorb:
                mid = 0.5 * (k0 + k1)
                if left is not None and right is not None:
                    runs[i - 1][2] = mid
                    runs[i + 1][1] = mid
                elif left is not None:
                    runs[i - 1][2] = k1
                else:
                    runs[i + 1][1] = k0
                del runs[i]
                changed = True
            if changed:
                break
        # merge neighbours with the same label
        merged = []
        for r in runs:
            if merged and merged[-1][0] == r[0]:
                merged[-1][2] = r[2]
            else:
                merged.append(list(r))
        runs = merged
    return runs


def simplify_structure(struct):
    """Bang arcs next to interior arcs become part of them: a piecewise-constant torque
    meets its bound exactly and the junction (a kink of M) costs no order, whereas a
    separate arc adds a nearly flat unknown.  Boundary arcs (taut, speed) stay separate:
    piecewise constant, they would satisfy the constraint only at the nodes."""
    out = [list(a) for a in struct]
    if any(a[1] == INTERIOR for a in out):
        for i, a in enumerate(out):
            if arc_kind(a[1]).bang:
                left = out[i - 1] if i > 0 and out[i - 1][0] == a[0] else None
                right = out[i + 1] if i + 1 < len(out) and out[i + 1][0] == a[0] else None
                if (left is not None and left[1] == INTERIOR) or (right is not None and right[1] == INTERIOR):
                    a[1] = INTERIOR
    merged = []
    for a in out:
        if merged and merged[-1][0] == a[0] and merged[-1][1] == a[1]:
            merged[-1][3] = a[3]
            merged[-1][4] += a[4]
        else:
            merged.append(a)
    return [tuple(a) for a in merged]


def _opposite_bangs(first: str, second: str) -> bool:
    """Are two labels the two bounds of the torque?"""
    return arc_kind(first).sign * arc_kind(second).sign < 0


def has_bang_bang_junction(struct) -> bool:
    """Does the torque switch directly from one bound to the other within a mode?"""
    return any(a[0] == b[0] and _opposite_bangs(a[1], b[1]) for a, b in zip(struct, struct[1:]))


def with_taut_junctions(struct):
    """The structure with a short boundary arc of the taut-rope constraint inserted at every
    direct switch between the two torque bounds (a tenth of the shorter neighbour)."""
    out = []
    for i, a in enumerate(struct):
        a = list(a)
        if out and out[-1][0] == a[0] and _opposite_bangs(out[-1][1], a[1]):
            prev = out[-1]
            dt = 0.1 * min(prev[3] - prev[2], a[3] - a[2])
            out.append([a[0], "taut", prev[3] - dt / 2, prev[3] + dt / 2, 1])
            prev[3] -= dt / 2
            a[2] += dt / 2
        out.append(a)
    return [tuple(a) for a in out]


def with_final_bang(struct, kind: str):
    """The structure with a short bang arc (``kind``, a tenth of the last arc) appended."""
    out = [list(a) for a in struct]
    last = out[-1]
    dt = 0.1 * (last[3] - last[2])
    last[3] -= dt
    out.append([last[0], kind, last[3], last[3] + dt, 1])
    return [tuple(a) for a in out]


def arcs_from_structure(struct, control: str, free_min: int = ARC_INTERVALS) -> list[Arc]:
    """The arcs of a structure: interior ones of the kind of ``control`` on at least
    ``free_min`` intervals (as many as they had), the others on :data:`ARC_INTERVALS`."""
    arcs = []
    for mode, kind, _t0, _t1, n in struct:
        if kind == INTERIOR:
            arcs.append(Arc(mode, max(free_min, n), CONTROL_KINDS[control]))
        else:
            arcs.append(Arc(mode, ARC_INTERVALS, kind))
    return arcs


# ---------------------------------------------------------------------------------------
# meshes of interior arcs
# ---------------------------------------------------------------------------------------
def equidistributed_fractions(a: ArcSolution, n_new: int, max_ratio: float = 8.0) -> np.ndarray:
    """Interval fractions for ``n_new`` intervals that equidistribute the error of the torque
    representation of arc ``a`` (:meth:`~winchocp.ocp.arcs.ArcKind.mesh_density`: ``h^3 |M'|^2``
    per interval for a piecewise-constant torque, ``h^5 |M''|^2`` for a piecewise-linear one).
    The ratio of the largest to the smallest interval is capped at ``max_ratio`` so that the
    states stay resolved."""
    b = a.breaks
    h = np.diff(b)
    if a.n < 4:
        return np.full(n_new, 1.0 / n_new)
    rho = a.arc.spec.mesh_density(a)
    rho = np.convolve(np.pad(rho, 2, mode="edge"), np.ones(5) / 5, mode="valid")
    top = float(rho.max())
    if not top > 0 or not np.all(np.isfinite(rho)):
        return np.full(n_new, 1.0 / n_new)
    rho = np.maximum(rho, top / max_ratio)
    cdf = np.concatenate([[0.0], np.cumsum(rho * h)])
    levels = np.linspace(0.0, cdf[-1], n_new + 1)
    new_b = np.interp(levels, cdf, b)
    fr = np.diff(new_b)
    return fr / fr.sum()


def uniform_fractions(arcs: Sequence[Arc]) -> list[np.ndarray]:
    """Uniform meshes of the arcs."""
    return [np.full(a.intervals, 1.0 / a.intervals) for a in arcs]


def fractions_from_torque(sol: Solution, t0: float, t1: float, n: int) -> np.ndarray:
    """Fractions of ``n`` intervals for a new interior arc over [t0, t1] (s), equidistributed
    for the torque of ``sol`` there (uniform where ``sol`` has fewer than three intervals in
    one arc over it)."""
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
                return equidistributed_fractions(sub, n)
    return np.full(n, 1.0 / n)


# ---------------------------------------------------------------------------------------
# a-posteriori error of piecewise-constant torques (objective ``effort``)
# ---------------------------------------------------------------------------------------
def _slopes(a: ArcSolution) -> tuple[np.ndarray, np.ndarray]:
    b = a.breaks
    mid = 0.5 * (b[:-1] + b[1:])
    return mid, np.gradient(a.M[:, 0], mid)


def projection_error(sol: Solution, counts: Sequence[int] | None = None) -> float:
    """Leading error term of the minimum of the integral of M^2 with piecewise-constant
    torques: sum over the intervals of ``free`` arcs of h^3 M'^2 / 12, the squared distance
    of the smooth optimal torque from its interval means (the first-order change of the
    objective vanishes at the optimum; the torque enters the dynamics linearly, which
    filters the zero-mean remainder).  ``counts``: predict it for that many intervals per
    arc, equidistributed for the torque of ``sol`` (:func:`equidistributed_fractions`),
    instead of evaluating it on the mesh of ``sol``."""
    total = 0.0
    for i, a in enumerate(sol.arcs):
        if not a.arc.spec.piecewise_constant or a.n < 3:
            continue
        mid, slope = _slopes(a)
        if counts is None:
            h = a.duration * a.frac
        else:
            fr = equidistributed_fractions(a, int(counts[i]))
            h = a.duration * fr
            b = a.t0 + np.concatenate([[0.0], np.cumsum(h)])
            slope = np.interp(0.5 * (b[:-1] + b[1:]), mid, slope)
        total += float(np.sum(h**3 * slope**2)) / 12.0
    return total
