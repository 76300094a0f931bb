"""Initial guesses of the optimal-control NLPs.

A constant torque that reaches the target, simulated with IDAS and stretched to a fixed T
(the first solve of :func:`winchocp.optimize`), or the interpolant of a previous
solution over all its collocation nodes (every later solve).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import IntegrationError
from .parts import Solution
from .problem import Problem


@dataclass
class Guess:
    """Node values (t, x, v, S, M) to interpolate, and the end time of each mode phase (s)."""
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    S: np.ndarray
    M: np.ndarray
    phase_ends: list     # end time of each mode phase

    def __call__(self, t):
        t = np.clip(np.asarray(t, float), self.t[0], self.t[-1])
        return tuple(np.interp(t, self.t, arr) for arr in (self.x, self.v, self.S, self.M))


def simulated_guess(pr: Problem) -> Guess:
    """A constant torque that reaches the target, simulated with IDAS; stretched to T."""
    from ..simulation import simulate

    x0, target, l = pr.values["x0"], pr.target, pr.values["l"]
    up = target >= x0
    t_end = 4.0 * pr.model.t_end
    candidates = ([pr.M_hold + f * (pr.Mmax - pr.M_hold) for f in (0.5, 0.8, 1.0)] if up
                  else [0.5 * pr.M_hold, 0.0])
    for Mg in candidates:
        try:
            traj = simulate(pr.case, pr.model_params(M=Mg), t_end=t_end, rtol=1e-8, atol=1e-10)
        except IntegrationError:   # a failed guess falls back to the next torque
            continue
        xs = traj.x
        hit = np.nonzero(xs >= target - 1e-12)[0] if up else np.nonzero(xs <= target + 1e-12)[0]
        if hit.size == 0 and not (up and target >= l and traj.status == "fully_wound"):
            continue
        k = int(hit[0]) if hit.size else xs.size - 1
        if k == 0:
            continue
        # cut where x reaches the target
        x1, x2 = xs[k - 1], xs[k]
        s = 1.0 if x2 == x1 else (target - x1) / (x2 - x1)
        t_hit = traj.t[k - 1] + s * (traj.t[k] - traj.t[k - 1])
        sl = slice(0, k)
        t = np.append(traj.t[sl], t_hit)
        arrs = [np.append(a[sl], a[k - 1] + s * (a[k] - a[k - 1])) for a in (traj.x, traj.v, traj.S)]
        mode = np.append(traj.mode[sl], traj.mode[k - 1])
        M = np.full(t.size, Mg)
        break
    else:
        T0 = pr.T or 5.0
        t = np.linspace(0.0, T0, 50)
        xg = x0 + (target - x0) * t / T0
        vg = np.full_like(t, (target - x0) / T0)
        F = pr.F
        S = np.array([float(F.tension(ti, [xi, vi], 0.0, pr.model.p_vector(dict(pr.values, M=pr.M_hold), pr.modes[0])))
                      for ti, xi, vi in zip(t, xg, vg)])
        arrs = [xg, vg, S]
        mode = np.full(t.size, pr.modes[0])
        M = np.full(t.size, pr.M_hold)
    x, v, S = arrs
    ends = []
    for m in pr.modes[:-1]:
        idx = np.nonzero(mode != m)[0]
        ends.append(float(t[idx[0]]) if idx.size else float(t[-1]) * (len(ends) + 1) / len(pr.modes))
    ends.append(float(t[-1]))
    if pr.T is not None:   # stretch the hoist to the fixed final time
        c = t[-1] / pr.T
        t = t / c
        v = v * c
        ends = [e / c for e in ends]
    return Guess(t, x, v, S, M, ends)


def solution_guess(sol: Solution, tau: np.ndarray) -> Guess:
    """Interpolant of a previous solution over all its nodes."""
    ts, xs, vs, Ss, Ms = [], [], [], [], []
    d = tau.size - 1
    for a in sol.arcs:
        tn = a.node_times(tau)
        X = a.node_states(d)
        ts.append(tn.ravel()); xs.append(X[0].ravel()); vs.append(X[1].ravel())
        Ss.append(a.S.ravel()); Ms.append(a.M.ravel())
    t = np.concatenate(ts)
    order = np.argsort(t, kind="stable")
    return Guess(t[order], *(np.concatenate(z)[order] for z in (xs, vs, Ss, Ms)),
                  [a.t_end for a in sol.arcs])
