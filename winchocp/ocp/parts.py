"""The pieces of the Radau collocation (:mod:`winchocp.ocp.transcription`): arcs, Radau IIA
nodes and Lagrange matrices, the DAE as CasADi functions of the transcription, the equations
of one collocation interval, and the containers of a solution.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import casadi as ca
import numpy as np

from ..caching import memoized
from ..models import get_model
from .arcs import ARC_KINDS, ArcKind


#: The objectives of :func:`winchocp.optimize`.
OBJECTIVES = ("time", "effort", "peak")


@dataclass(frozen=True)
class Arc:
    """One arc of the transcription: model ``mode``, number of ``intervals``, torque ``kind``
    (a name of :data:`~winchocp.ocp.arcs.ARC_KINDS`).  Hashable: it keys the NLP cache."""

    mode: int
    intervals: int
    kind: str = "free"

    def __post_init__(self):
        if self.kind not in ARC_KINDS:
            raise ValueError(f"arc kind {self.kind!r} not in {tuple(ARC_KINDS)}")
        if self.intervals < 1:
            raise ValueError("an arc needs at least one interval")

    @property
    def spec(self) -> ArcKind:
        """The :class:`~winchocp.ocp.arcs.ArcKind` of :attr:`kind`."""
        return ARC_KINDS[self.kind]


@memoized("Radau matrices", 16)
def radau(degree: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Radau IIA nodes ``tau`` (with 0 prepended, d + 1), derivative matrix ``C``
    (d + 1 x d) and quadrature weights ``B`` (d), from CasADi's ``collocation_points`` and
    ``collocation_coeff``.

    ``C[i, j]`` is the derivative at the collocation point ``tau[j + 1]`` of the Lagrange
    polynomial of node ``tau[i]``; ``B`` are the weights of the Radau IIA quadrature rule on
    the collocation points over [0, 1].  (The continuity coefficients ``collocation_coeff`` also returns are the values
    at 1, the unit vector of the last node, since the last Radau point is 1.)
    """
    points = ca.collocation_points(degree, "radau")
    C, _D, B = ca.collocation_coeff(points)
    tau = np.array([0.0] + list(points))
    B = np.array(ca.DM(B)).ravel()
    if degree == 1:
        # B integrates the basis on 0 and the collocation points; from degree 2 on, node 0
        # has weight 0 in it, so B is the Radau IIA rule on the collocation points alone.  At
        # degree 1 node 0 weighs 1/2, and the rule on the one point s = 1 (implicit Euler)
        # has weight 1: the quadrature of a boundary arc's M^2 needs the rule.
        B = np.array([1.0])
    return tau, np.array(ca.DM(C)), B


def lagrange_matrix(tau: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Matrix L with ``L[q, i]`` = Lagrange polynomial of node ``tau[i]`` at ``s[q]``."""
    s = np.atleast_1d(np.asarray(s, float))
    L = np.ones((s.size, tau.size))
    for i in range(tau.size):
        for k in range(tau.size):
            if k != i:
                L[:, i] *= (s - tau[k]) / (tau[i] - tau[k])
    return L


# ---------------------------------------------------------------------------------------
# point functions built from the model's DAE
# ---------------------------------------------------------------------------------------


class DaeFunctions:
    """CasADi functions of one DAE (one case and option set) with the torque as an input."""

    def __init__(self, model, options: Mapping[str, Any]):
        self.model = model
        self.dae = dae = model.dae(options)
        names = list(dae.p_names)
        self.i_M = names.index("M")
        self.n_phys = len(model.physical)
        t, x, z = dae.t, dae.x, dae.z
        p = dae.p
        outs = dae.outputs
        self.has_guard = dae.mode_guard is not None
        self.time_dependent = any(ca.depends_on(e, t) for e in (dae.ode, dae.alg, outs["taut"]))
        guard = dae.mode_guard if self.has_guard else ca.SX(0)
        # one point: (t, x, S, p) -> ode, alg, taut, a, guard   (p includes M and mode)
        self.point = ca.Function("point", [t, x, z, p],
                                 [dae.ode, dae.alg, outs["taut"], outs["a"], guard],
                                 ["t", "x", "z", "p"], ["ode", "alg", "taut", "a", "guard"])
        self.outputs = dae.output_function
        self.tension = dae.tension_function
        self.names = dae.output_names

    def p_matrix(self, phys: ca.SX, M_row: ca.SX, mode: int, count: int) -> ca.SX:
        """Parameter columns for ``count`` points: physical values, torque row, mode."""
        before = phys[: self.i_M]
        after = phys[self.i_M + 1: self.n_phys]
        rows = []
        if before.numel():
            rows.append(ca.repmat(before, 1, count))
        rows.append(M_row if M_row.shape[1] == count else ca.repmat(M_row, 1, count))
        if after.numel():
            rows.append(ca.repmat(after, 1, count))
        rows.append(ca.DM.ones(1, count) * float(mode))
        return ca.vertcat(*rows)


@memoized("OCP DAE functions", 64)
def dae_functions(case: str, option_key: tuple) -> DaeFunctions:
    model = get_model(case)
    return DaeFunctions(model, dict(option_key))


# ---------------------------------------------------------------------------------------
# the transcription
# ---------------------------------------------------------------------------------------


@memoized("collocation intervals", 256)
def interval_function(case: str, option_key: tuple, degree: int, mode: int) -> ca.Function:
    """The equations of one collocation interval as an SX function (mapped over a mesh).

    Inputs: start state ``xs`` (2), states at the Radau points ``Xc`` (2 x d), tensions
    ``Sc`` (1 x d) and ``S0`` (interval start), torques ``Mc`` (1 x d) and ``M0``, start
    time ``t0``, step ``h``, physical parameters ``phys``.  Outputs: collocation residuals
    (2 x d), algebraic residuals at the points and the start, S/ms there, acceleration there,
    and the mode guard at the points.
    """
    F = dae_functions(case, option_key)
    tau, C, _ = radau(degree)
    d = degree
    sx = ca.SX.sym
    xs, Xc, Sc, S0 = sx("xs", 2), sx("Xc", 2, d), sx("Sc", 1, d), sx("S0")
    Mc, M0, t0, h, phys = sx("Mc", 1, d), sx("M0"), sx("t0"), sx("h"), sx("phys", F.n_phys)
    tc = t0 + h * ca.DM(tau[1:]).T
    pc = F.p_matrix(phys, Mc, mode, d)
    p0 = F.p_matrix(phys, M0, mode, 1)
    ode_c, alg_c, taut_c, a_c, guard_c = F.point.map(d)(tc, Xc, Sc, pc)
    _, alg_0, taut_0, a_0, _ = F.point(t0, xs, S0, p0)
    coll = ca.mtimes(ca.horzcat(xs, Xc), ca.DM(C)) - h * ode_c
    return ca.Function(
        f"interval_{case}_{mode}", [xs, Xc, Sc, S0, Mc, M0, t0, h, phys],
        [coll, alg_c, alg_0, taut_c, taut_0, a_c, a_0, guard_c],
        ["xs", "Xc", "Sc", "S0", "Mc", "M0", "t0", "h", "phys"],
        ["coll", "alg", "alg0", "taut", "taut0", "acc", "acc0", "guard"])


@dataclass
class ArcSolution:
    """Numbers of one arc after a solve (numpy; node arrays have ``d + 1`` columns per
    interval: its start, where the interval's torque begins, and its Radau points)."""

    arc: Arc
    t0: float
    duration: float
    frac: np.ndarray          # interval fractions of the arc (sum 1)
    X: np.ndarray             # 2 x (n d + 1): states at interval starts and collocation points
    S: np.ndarray             # n x (d + 1): tension at the nodes
    M: np.ndarray             # n x (d + 1): torque at the nodes
    taut: np.ndarray          # n x (d + 1): S/ms at the nodes

    @property
    def n(self) -> int:
        return self.arc.intervals

    @property
    def breaks(self) -> np.ndarray:
        return self.t0 + self.duration * np.concatenate([[0.0], np.cumsum(self.frac)])

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration

    def node_times(self, tau: np.ndarray) -> np.ndarray:
        b = self.breaks
        h = np.diff(b)
        return b[:-1, None] + h[:, None] * tau[None, :]

    def node_states(self, d: int) -> np.ndarray:
        """(2, n, d+1) array of the states at each interval's nodes."""
        idx = np.arange(self.n)[:, None] * d + np.arange(d + 1)[None, :]
        return self.X[:, idx]


@dataclass
class Solution:
    status: str
    success: bool
    iterations: int
    solve_s: float
    objective: float
    arcs: list
    w: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    peak: float | None = None
    #: CasADi's multipliers of the NLP parameters: minus the gradient of the Lagrangian
    #: f + lam_g^T g in p at the solution (:mod:`winchocp.ocp.sensitivity`)
    lam_p: np.ndarray | None = None

    @property
    def T(self) -> float:
        return self.arcs[-1].t_end
