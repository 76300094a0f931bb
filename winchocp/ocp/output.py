"""An optimal-control solution turned into an :class:`~winchocp.results.OptimalResult`
(:func:`winchocp.optimize`): the trajectory on the collocation grid, the model outputs there,
the switching times (arc junctions and exits from a torque bound) and a sampler of any
output at any time.
"""
from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from .arcs import arc_kind
from .parts import Solution, lagrange_matrix
from .problem import Problem
from .structure import interval_labels

# ---------------------------------------------------------------------------------------
# the result
# ---------------------------------------------------------------------------------------
def optimal_result(cls, pr, tr, sol, degree, refinements, iterations, wall, ipopt_s, ver, status, converged,
                   tols, history, message, derivatives=None):
    """The result of class ``cls`` (:class:`~winchocp.results.OptimalResult`) of problem
    ``pr`` from the solution ``sol`` of transcription ``tr``, with what the stages of
    :func:`winchocp.optimize` report: the mesh refinements, IPOPT's iterations and time
    (``ipopt_s``, s) and the wall time (s), the verification ``ver``, the status, whether it
    converged, the tolerances met, the history, the message and, where they were asked for,
    the sensitivities of the optimum with their units (two mappings, or None)."""
    from ..results import MeshInfo, Verification

    tau = tr.tau
    d = degree
    ts, xs, vs, Ss, Ms, modes = [], [], [], [], [], []
    arcs = []
    for a in sol.arcs:
        tn = a.node_times(tau).ravel()
        X = a.node_states(d).reshape(2, -1)
        ts.append(tn); xs.append(X[0]); vs.append(X[1]); Ss.append(a.S.ravel()); Ms.append(a.M.ravel())
        modes.append(np.full(tn.size, a.arc.mode))
        arcs.append((a.arc.kind, a.arc.mode, float(a.t0), float(a.t_end), a.arc.intervals))
    t = np.concatenate(ts)
    x, v, S, M = (np.concatenate(z) for z in (xs, vs, Ss, Ms))
    mode = np.concatenate(modes)
    outs = _outputs_at(pr, t, x, v, S, M, mode)
    switching = [float(arcs[i][3]) for i in range(len(arcs) - 1) if arcs[i][0] != arcs[i + 1][0]]
    switching = tuple(sorted(switching + _bound_exits(pr, sol, degree)))
    mode_sw = tuple(float(arcs[i][3]) for i in range(len(arcs) - 1) if arcs[i][1] != arcs[i + 1][1])
    total = int(sum(a.arc.intervals for a in sol.arcs))
    first = next((h.get("first_intervals", h["intervals"]) for h in history
                  if h["stage"] in ("uniform", "warm restart")), total)
    mesh = MeshInfo(intervals=total, degree=int(degree), refinements=int(refinements),
                    first_intervals=int(first))
    params = {k: float(val) for k, val in pr.values.items() if k != "M"}
    params.update(Mmax=pr.Mmax, target=pr.target, taut_margin=pr.margin)
    if pr.T is not None:
        params["T"] = pr.T
    if pr.v_max is not None:
        params["v_max"] = pr.v_max
    if pr.dM_max is not None:
        params["dM_max"] = pr.dM_max
    verification = Verification(x_error=float(ver["x_error"]), v_error=float(ver["v_error"]),
                                max_path_violation=float(ver["max_path_violation"]),
                                message=str(ver.get("failure", "")))
    sampler = _Sampler(pr, sol, tau, pr.bound_torque(sol))
    sensitivities, units = derivatives if derivatives is not None else ({}, {})
    return cls(case=pr.case, objective=pr.objective, status=status, T=float(sol.T),
               objective_value=float(sol.objective), iterations=int(iterations),
               solve_s=float(wall), ipopt_s=float(ipopt_s), switching_times=switching, mesh=mesh,
               verification=verification, params=params, options=dict(pr.options),
               t=t, x=x, v=v, S=S, M=M, omega=outs["omega"], r=outs["r"], taut=outs["taut"],
               mode=mode, arcs=tuple(arcs), mode_switch_times=mode_sw, converged=bool(converged),
               tolerances=tols, history=tuple(history), message=message, sensitivities=sensitivities,
               sensitivity_units=units, _sampler=sampler)


def _bang_sign(pair: tuple[str, str]) -> float:
    """For interval labels (interior, bang) or (bang, interior): the bang's sign; else 0."""
    first, second = (arc_kind(label) for label in pair)
    if first.interior == second.interior:
        return 0.0
    return second.sign if first.interior else first.sign


def _bound_exits(pr: Problem, sol: Solution, degree: int) -> list[float]:
    """Where the torque of an interior arc leaves (or reaches) its bound: the line through
    the next three interior interval values, at their midpoints, meets the bound."""
    Mb = pr.bound_torque(sol)
    out = []
    for a in sol.arcs:
        if not a.arc.spec.interior or a.n < 4:
            continue
        labels = interval_labels(pr, a, Mb, degree)
        b = a.breaks
        mid = 0.5 * (b[:-1] + b[1:])
        for k in range(a.n - 1):
            sign = _bang_sign((labels[k], labels[k + 1]))
            if sign == 0.0:
                continue
            bound = sign * Mb
            leaving = not arc_kind(labels[k]).interior   # from the bound into the interior
            idx = list(range(k + 1, min(k + 4, a.n))) if leaving else list(range(max(k - 2, 0), k + 1))
            if len(idx) < 2:
                continue
            slope, icpt = np.polyfit(mid[idx], a.M[idx, 0], 1)
            if slope == 0:
                continue
            out.append(float(np.clip((bound - icpt) / slope, b[max(k - 1, 0)], b[min(k + 2, a.n)])))
    return out


def _outputs_at(pr: Problem, t, x, v, S, M, mode) -> dict:
    """The model's outputs at the points (t, x, v, S, M, mode), by name."""
    F = pr.F
    P = np.vstack([pr.p_columns(M, 0)[:-1], mode[None, :]])
    out = np.asarray(F.outputs.map(t.size)(t[None, :], np.vstack([x, v]), S[None, :], P))
    return {name: out[i] for i, name in enumerate(F.names)}


class _Sampler:
    """Evaluates the collocation solution at arbitrary times (see OptimalResult.sample)."""

    def __init__(self, pr: Problem, sol: Solution, tau: np.ndarray, Mb: float):
        self.pr, self.tau, self.Mb = pr, tau, Mb
        self.arcs = sol.arcs
        self.d = tau.size - 1

    def __call__(self, name: str, t) -> np.ndarray | float:
        """``name`` at times ``t`` (any shape; a float for a scalar).  At a jump of the torque
        (and of S) -- an interval boundary or an arc junction -- the right limit, as on the
        grid; at T the left one."""
        shape = np.shape(t)
        if np.asarray(t).dtype.kind not in "iuf":  # "1.0" would be taken as a time
            raise ParameterError("t", f"{t!r} is not a time or an array of times", "numbers in [0, T] s")
        out = self._sample(name, np.asarray(t, float).ravel())
        return float(out[0]) if shape == () else out.reshape(shape)

    def _sample(self, name: str, t: np.ndarray) -> np.ndarray:
        pr, d = self.pr, self.d
        x = np.empty(t.size); v = np.empty(t.size); M = np.empty(t.size); mode = np.empty(t.size)
        T = self.arcs[-1].t_end
        if not np.all(np.isfinite(t)) or np.any(t < -1e-12) or np.any(t > T + 1e-9 * max(1.0, T)):
            raise ParameterError("t", "outside the optimal trajectory", f"finite times in 0 <= t <= T = {T:.6g} s")
        for i, ti in enumerate(t.tolist()):
            a = next((a for a in self.arcs if ti < a.t_end), self.arcs[-1])
            b = a.breaks
            k = int(np.clip(np.searchsorted(b, ti, side="right") - 1, 0, a.n - 1))
            s = (ti - b[k]) / (b[k + 1] - b[k])
            L = lagrange_matrix(self.tau, np.array([s]))[0]
            X = a.X[:, k * d: k * d + d + 1]
            x[i], v[i] = X @ L
            M[i] = a.arc.spec.sample_torque(a.M[k], L)
            mode[i] = a.arc.mode
        if name in ("x", "v", "M", "mode"):
            return {"x": x, "v": v, "M": M, "mode": mode}[name]
        F = pr.F
        P = np.vstack([pr.p_columns(M, 0)[:-1], mode[None, :]])
        S = np.asarray(F.tension.map(t.size)(t[None, :], np.vstack([x, v]), 0.0, P)).ravel()
        if name == "S":
            return S
        if name not in F.names:
            raise ParameterError(name, "unknown output", ", ".join(("x", "v", "M", "S") + F.names))
        return _outputs_at(pr, t, x, v, S, M, mode)[name]
