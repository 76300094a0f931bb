"""Boundary arcs of a path constraint: the torque is an algebraic unknown at every node (the
interval starts and the Radau points), fixed by the constraint held active --
``taut``: S/ms = taut_margin (index 1: the tension depends on M), ``speed``: ``|v| = v_max``,
i.e. a = 0."""
from __future__ import annotations

import casadi as ca
import numpy as np

from .base import ArcKind, ArcSymbols, ArcTorque, start_torque_block, torque_block


class BoundaryArc(ArcKind):
    """The torque that holds a constraint active; ``row`` is the constraint's entry in the
    explicit-form outputs [S/ms, S, guard, d guard/dx (2), a] of the re-simulation."""

    algebraic = True
    row: int = 0

    def goal(self, margin: float) -> float:
        """The value the constrained output is held at."""
        raise NotImplementedError  # pragma: no cover

    def allocate(self, W, ia, n, d):
        W.alloc(torque_block(ia), 1, n * d)
        W.alloc(start_torque_block(ia), 1, n)

    def torque(self, sym: ArcSymbols) -> ArcTorque:
        Mc, M0 = sym.W[torque_block(sym.ia)], sym.W[start_torque_block(sym.ia)]
        return ArcTorque(M0=M0, Mc=Mc)

    def peak_torques(self, sym, torque):
        return ca.horzcat(torque.M0, torque.Mc)

    def effort(self, sym, torque):
        """Radau quadrature of M^2 over each interval."""
        Md = ca.reshape(torque.Mc, sym.d, sym.n)
        return ca.dot(ca.mtimes(ca.DM(sym.B).T, Md * Md), sym.h)

    def initial_torque(self, ia, n, d, Mb, guess, breaks, tau, sampled):
        Mc, M0 = (np.clip(M, -Mb, Mb) for M in sampled)
        return {torque_block(ia): Mc, start_torque_block(ia): M0}, Mc, M0

    def node_torques(self, W, w, ia, n, tau, Mb):
        return np.hstack([W.get(w, start_torque_block(ia)).reshape(n, 1),
                          W.get(w, torque_block(ia)).reshape(n, tau.size - 1)])

    def replay_pieces(self, a, Mb, substeps):
        """One span over the arc, starting from the arc's first torque (the integrator
        makes it consistent)."""
        return [(a.duration, a.M[0, 0], a.n * substeps)]

    def replay_inputs(self, pr, explicit, mode, t0, dur, x_start, M_val):
        """The consistent start: the constrained output is affine in M."""
        p = np.asarray(pr.model.p_vector(pr.values, mode, M=float(M_val)), float)
        e0 = explicit(t0, x_start, np.asarray(pr.model.p_vector(pr.values, mode, M=0.0), float))
        e1 = explicit(t0, x_start, np.asarray(pr.model.p_vector(pr.values, mode, M=1.0), float))
        row = self.row
        M_c = (self.goal(pr.margin) - e0[row]) / (e1[row] - e0[row])
        S_c = e0[1] + M_c * (e1[1] - e0[1])
        return np.array([S_c, M_c]), np.concatenate([np.delete(p, pr.F.i_M), [t0, dur, pr.margin]])

    def replay_torque(self, M_val, result, points):
        return result[1][1]

    def sample_torque(self, M_nodes, L):
        return M_nodes @ L


class TautArc(BoundaryArc):
    """``taut``: S/ms = taut_margin."""

    name = "taut"
    integrator = "taut"
    row = 0

    def goal(self, margin):
        return margin

    def taut_bounds(self, margin):
        return margin, margin


class SpeedArc(BoundaryArc):
    """``speed``: ``|v| = v_max``, held by a = 0 (the speed bound itself bounds the states)."""

    name = "speed"
    integrator = "speed"
    extra_outputs = ("acc", "acc0")
    row = 5

    def goal(self, margin):
        return 0.0
