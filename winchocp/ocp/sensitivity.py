"""Sensitivities of an optimum: the derivative of the optimal objective -- T* (s) for
``time``, J* (N^2 m^2 s) for ``effort``, the peak (N m) for ``peak`` -- in every parameter
of the case and of the problem, from the solved NLP (:func:`optimum_sensitivities`).

By the envelope theorem the derivative of the optimal value V(q) of the NLP

    min f(w, p)  subject to  lbg <= g(w, p) <= ubg,  lbw <= w <= ubw,

whose parameters p and bounds depend on a number q, is the partial derivative in q of its
Lagrangian at the optimum.  In CasADi's convention the Lagrangian is f + lam_g^T g + lam_x^T w,
a multiplier being positive at an active upper bound and negative at an active lower one
(for an equality, or a fixed unknown, its sign says which way it pushes), and ``lam_p`` is
minus the gradient of f + lam_g^T g in p.  So

    dV/dq = -lam_p^T dp/dq - lam_x+^T dubw/dq - lam_x-^T dlbw/dq - lam_g+^T dubg/dq - lam_g-^T dlbg/dq

with lam+ = max(lam, 0) and lam- = min(lam, 0): a bound that holds the optimum back costs
its multiplier per unit it is moved in.  The numbers of a problem enter the NLP either as
parameters (the physical parameters, ``Mmax`` in bang arcs, ``dM_max``) or as bounds
(``x0`` and ``v0`` fix the initial state, ``target`` and ``T`` the final one, ``Mmax`` bounds
the torque unknowns and the peak, ``taut_margin`` the constraint S/ms >= taut_margin,
``v_max`` the speeds, ``l`` the wound length x <= l); the derivatives of the NLP's inputs
(:func:`~winchocp.ocp.bounds.nlp_parameters`, :func:`~winchocp.ocp.bounds.nlp_bounds`) in
q are central differences of the functions that build them, exact up to rounding where
they are affine in q, as they all are.  The objective's scale (an NLP parameter: Mmax^2 T for
``effort``, Mmax for ``peak``) is held: the optimum, scale times V, does not depend on it.

The multipliers are those of the solution polished: re-solved from it with IPOPT's barrier
parameter driven to 1e-16 (:meth:`~winchocp.ocp.transcription.Transcription.polish`, 3-5
iterations).  At the solves' barrier floor, mu = 1e-11, a bound next to an active one keeps
a multiplier of about mu / slack, and summed over the nodes near the end of a hoist these
take up to 1e-4 of the multiplier of the target (case 1 ``effort``: the bounds x <= l);
polished, the derivatives agree with those of a solve at tol 1e-14 to ~1e-9.

The NLP is the final one of :func:`winchocp.optimize`.  After ``refine`` that is the
arc-structured problem, whose arc durations are unknowns: the switching times move with
the parameters, and the derivative is that of the optimum itself, not of a mesh.  The mesh
inside each arc (its interval fractions, NLP parameters) is held, a numerical choice whose
effect is within the objective's tolerance.  With ``refine=False`` the derivative is that
of the uniform mesh's optimum, as inexact as that optimum is.

A parameter enters :data:`PROBLEM_PARAMETERS` with the field of
:class:`~winchocp.ocp.problem.Problem` that holds it: a new limit that is an NLP parameter
or bound, read from that field by :meth:`~winchocp.ocp.problem.Problem.prob`, is one line there.
"""
from __future__ import annotations

import math
from dataclasses import replace
from types import MappingProxyType

import numpy as np

from .parts import Solution
from .problem import OCP_PARAMETERS, Problem

#: the problem's parameters whose derivative an optimum reports -> the field of
#: :class:`~winchocp.ocp.problem.Problem` that holds it; reported where that field is set
#: (``T`` for ``effort`` and ``peak``, ``v_max`` and ``dM_max`` when given)
PROBLEM_PARAMETERS = MappingProxyType({
    "Mmax": "Mmax",
    "target": "target",
    "T": "T",
    "taut_margin": "margin",
    "v_max": "v_max",
    "dM_max": "dM_max",
})

#: unit of the optimal objective of each objective
OBJECTIVE_UNITS = MappingProxyType({"time": "s", "effort": "N^2 m^2 s", "peak": "N m"})

#: relative step of the central differences of the NLP's inputs (exact for affine inputs;
#: for any smooth one the error is of order STEP^2)
STEP = 1e-4


def parameter_names(pr: Problem) -> tuple[str, ...]:
    """The names whose derivative the optimum of ``pr`` reports: the model's parameters in
    its order (the torque ``M``, the control, left out), then the problem's that are set."""
    model = tuple(p.name for p in pr.model.parameters if p.name != "M")
    return model + tuple(name for name, fld in PROBLEM_PARAMETERS.items() if getattr(pr, fld) is not None)


def parameter_value(pr: Problem, name: str) -> float:
    """The value of parameter ``name`` in ``pr``."""
    if name in PROBLEM_PARAMETERS:
        return float(getattr(pr, PROBLEM_PARAMETERS[name]))
    return float(pr.values[name])


def moved(pr: Problem, name: str, step: float) -> Problem:
    """``pr`` with parameter ``name`` moved by ``step`` (in its unit), and nothing else --
    but the target, where none was given: it is the rope length, and moves with ``l``."""
    if name in PROBLEM_PARAMETERS:
        fld = PROBLEM_PARAMETERS[name]
        return replace(pr, **{fld: getattr(pr, fld) + step})
    out = replace(pr, values=dict(pr.values, **{name: pr.values[name] + step}))
    if name == "l" and pr.target_follows_l:
        out = replace(out, target=pr.target + step)
    return out


def sensitivity_units(pr: Problem) -> dict[str, str]:
    """Unit of each derivative: the objective's unit per the parameter's (``s per N m``;
    ``per unit`` for a dimensionless parameter)."""
    per = OBJECTIVE_UNITS[pr.objective]
    units = {p.name: p.unit for p in pr.model.parameters}
    units.update({name: spec[0] for name, spec in OCP_PARAMETERS.items()})
    return {name: f"{per} per {units[name] or 'unit'}" for name in parameter_names(pr)}


def _inputs(tr, pr: Problem, fracs, scale: float) -> tuple[np.ndarray, ...]:
    """The NLP's parameter vector and bounds (p, lbw, ubw, lbg, ubg) for ``pr``, with the
    objective's scale held at ``scale``."""
    prob = pr.prob(obj_scale=scale)
    return (tr.parameters(prob, fracs),) + tuple(tr.bounds(prob))


def _difference(hi: np.ndarray, lo: np.ndarray, span: float) -> np.ndarray:
    """(hi - lo) / span, 0 where a bound is infinite on both sides."""
    both = np.isfinite(hi) & np.isfinite(lo)
    return np.where(both, hi - np.where(both, lo, 0.0), 0.0) / span


def _dot(weight: np.ndarray, derivative: np.ndarray) -> float:
    """weight . derivative over the few entries where the derivative is not 0 (the
    multipliers hold subnormal numbers, on which a full dot product is a hundred times
    slower)."""
    nonzero = np.flatnonzero(derivative)
    return float(weight[nonzero] @ derivative[nonzero])


def optimum_sensitivities(pr: Problem, tr, sol: Solution | None, fracs) -> dict[str, float]:
    """d(optimal objective)/d(parameter) for every name of :func:`parameter_names`, from
    the multipliers of ``sol``, a solution of transcription ``tr`` on the mesh ``fracs``
    (polished: :meth:`~winchocp.ocp.transcription.Transcription.polish`; see the module doc);
    NaN where there is none (None, or a solve that did not succeed: its multipliers are no
    optimum's)."""
    names = parameter_names(pr)
    if sol is None or not sol.success or sol.lam_p is None:
        return {name: math.nan for name in names}
    scale = float(pr.prob()["obj_scale"])
    lam_x, lam_g = sol.lam_x, sol.lam_g
    # the multipliers of the inputs (p, lbw, ubw, lbg, ubg): dV/dq = -sum of weight . d input/dq
    weights = (sol.lam_p, np.minimum(lam_x, 0.0), np.maximum(lam_x, 0.0),
               np.minimum(lam_g, 0.0), np.maximum(lam_g, 0.0))
    out = {}
    for name in names:
        step = STEP * max(abs(parameter_value(pr, name)), 1.0)
        hi = _inputs(tr, moved(pr, name, step), fracs, scale)
        lo = _inputs(tr, moved(pr, name, -step), fracs, scale)
        dV = -sum(_dot(w, _difference(a, b, 2.0 * step)) for w, a, b in zip(weights, hi, lo))
        out[name] = scale * dV
    return out
