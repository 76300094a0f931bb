"""Interior arcs: the torque is chosen freely, piecewise constant (``free``) or continuous
piecewise linear (``linear``) on the arc's mesh."""
from __future__ import annotations

import casadi as ca
import numpy as np

from .base import ArcKind, ArcSymbols, ArcTorque, TorqueChain, torque_block


class ConstantTorque(ArcKind):
    """``free``: one torque unknown per interval, constant over it (the default)."""

    name = "free"
    interior = True
    piecewise_constant = True

    def allocate(self, W, ia, n, d):
        W.alloc(torque_block(ia), 1, n)

    def torque(self, sym: ArcSymbols) -> ArcTorque:
        U = sym.W[torque_block(sym.ia)]
        return ArcTorque(M0=U, Mc=ca.reshape(ca.repmat(U, sym.d, 1), 1, sym.n * sym.d), U=U)

    def peak_torques(self, sym, torque):
        return sym.W[torque_block(sym.ia)]

    def effort(self, sym, torque):
        U = torque.U
        return ca.dot(U * U, sym.h)

    def add_torque_constraints(self, G, sym, torque, chain: TorqueChain) -> None:
        """The steps join the chain a rate bound ties together."""
        chain.steps.append(torque.U)
        chain.step_lengths.append(sym.h)
        chain.linear_end = None

    def initial_torque(self, ia, n, d, Mb, guess, breaks, tau, sampled):
        U = np.clip(guess(0.5 * (breaks[:-1] + breaks[1:]))[3], -Mb, Mb)   # at the midpoints
        return {torque_block(ia): U}, np.repeat(U, d), U

    def node_torques(self, W, w, ia, n, tau, Mb):
        return np.repeat(W.get(w, torque_block(ia)).reshape(n, 1), tau.size, axis=1)

    def replay_pieces(self, a, Mb, substeps):
        """One span per interval: a restart at every torque step."""
        h = a.duration * a.frac
        return [(h[k], a.M[k, 0], substeps) for k in range(a.n)]


class LinearTorque(ArcKind):
    """``linear``: continuous piecewise linear, one torque unknown per mesh point."""

    name = "linear"
    interior = True
    integrator = "linear"

    def allocate(self, W, ia, n, d):
        W.alloc(torque_block(ia), 1, n + 1)

    def torque(self, sym: ArcSymbols) -> ArcTorque:
        U = sym.W[torque_block(sym.ia)]
        Ua, Ub = U[:, : sym.n], U[:, 1:]
        tau_c = ca.DM(sym.tau[1:])
        Mc = ca.reshape(ca.mtimes(1 - tau_c, Ua) + ca.mtimes(tau_c, Ub), 1, sym.n * sym.d)
        return ArcTorque(M0=Ua, Mc=Mc, U=U, M1=Ub)

    def peak_torques(self, sym, torque):
        return sym.W[torque_block(sym.ia)]

    def effort(self, sym, torque):
        """Exact for the linear torque: the mean of M^2 over an interval is
        (Ma^2 + Ma Mb + Mb^2) / 3."""
        Ua, Ub = torque.M0, torque.M1
        return ca.dot((Ua * Ua + Ua * Ub + Ub * Ub) / 3, sym.h)

    def add_torque_constraints(self, G, sym, torque, chain: TorqueChain) -> None:
        """The rate bound on each interval's slope, and continuity with a linear arc before."""
        U, Ua, Ub, ia = torque.U, torque.M0, torque.M1, sym.ia
        if sym.rate:   # |dM/dt| <= dM_max, written without dividing by h
            G.add(f"rate_hi{ia}", (Ub - Ua) - sym.P["dM_max"] * sym.h)
            G.add(f"rate_lo{ia}", (Ub - Ua) + sym.P["dM_max"] * sym.h)
        if chain.linear_end is not None:   # the torque stays continuous
            G.add(f"cont{ia}", U[:, 0] - chain.linear_end)
        chain.linear_end = U[:, sym.n]

    def initial_torque(self, ia, n, d, Mb, guess, breaks, tau, sampled):
        U = np.clip(guess(breaks)[3], -Mb, Mb)
        Mc = (U[:-1, None] * (1 - tau[None, 1:]) + U[1:, None] * tau[None, 1:]).ravel()
        return {torque_block(ia): U}, Mc, U[:-1]

    def node_torques(self, W, w, ia, n, tau, Mb):
        U = W.get(w, torque_block(ia)).ravel()
        return U[:-1, None] * (1 - tau[None, :]) + U[1:, None] * tau[None, :]

    def replay_pieces(self, a, Mb, substeps):
        """One span per interval, the torque ramping between its end values."""
        h = a.duration * a.frac
        return [(h[k], (a.M[k, 0], a.M[k, -1]), substeps) for k in range(a.n)]

    def replay_inputs(self, pr, explicit, mode, t0, dur, x_start, M_val):
        p = np.asarray(pr.model.p_vector(pr.values, mode, M=float(M_val[0])), float)
        S0 = float(explicit(t0, x_start, p)[1])
        return S0, np.concatenate([np.delete(p, pr.F.i_M), [M_val[0], M_val[1], t0, dur]])

    def replay_torque(self, M_val, result, points):
        return M_val[0] + (M_val[1] - M_val[0]) * np.linspace(0.0, 1.0, points + 1)

    def sample_torque(self, M_nodes, L):
        return M_nodes @ L

    def mesh_density(self, a):
        """From the error ``h^5 |M''|^2`` of a piecewise-linear torque (``h ~ |M''|^-2/5``)."""
        b = a.breaks
        h = np.diff(b)
        M = np.append(a.M[:, 0], a.M[-1, -1])
        d1 = np.diff(M) / h
        mid = 0.5 * (b[:-1] + b[1:])
        d2 = np.gradient(d1, mid)
        return np.abs(d2) ** 0.4
