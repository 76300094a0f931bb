"""Direct collocation (Radau IIA) of the winch DAEs for optimal control.

The transcription is built from the model's own symbolic DAE (``dae.ode`` and ``dae.alg``):
no equation of motion is restated here.  The torque ``M`` is put into the ``M`` slot of the
DAE parameter vector, and the rope tension ``S`` is an algebraic unknown at every Radau
collocation point -- and at the start of every interval, where the interval's torque begins
to act, so that the taut-rope constraint S/ms >= taut_margin (the model's ``taut`` output)
also holds at the step of a piecewise-constant torque.

A problem is a sequence of *arcs*.  Each arc has a model mode (case ``ex2``: 0 ground,
1 hanging), a number of collocation intervals, a free duration and a *kind* that says how
the torque is represented on it:

``free``    piecewise constant, one unknown per interval (the default);
``linear``  continuous piecewise linear, one unknown per mesh point;
``upper``   ``M = +Mb`` and ``lower`` ``M = -Mb`` (bang arcs; ``Mb`` is ``Mmax``, or the
            peak variable of the ``peak`` objective);
``taut``    a boundary arc of the path constraint: ``M`` is an algebraic unknown at every
            node, fixed by ``S/ms = taut_margin`` (index 1: the tension depends on ``M``);
``speed``   a boundary arc of the speed bound: ``M`` algebraic, fixed by ``a = 0``.

The first solve has one ``free`` arc per mode; once its arc structure is detected the arcs
become phases of their own whose durations -- the switching times -- are unknowns (see
:mod:`winchocp.optimize`).  Case ``ex2`` changes mode where its mode guard vanishes
(x = l - h), imposed at the junction of the two phases.

The equations of one interval are a single SX function mapped over each arc's mesh inside
an MX graph, and so are its Jacobian and the Hessian of its Lagrangian, whose nonzeros are
placed into the NLP's by constant sparse matrices (:mod:`winchocp.ocp_derivatives`): the
build takes about the same time for any mesh and IPOPT evaluates SX code.  Interval end times are
unknowns tied to the arc durations by linear constraints, so every nonlinear equation
involves one interval only and the KKT matrix stays banded.  Everything that is a number of
the problem -- physical parameters, ``Mmax``, the mesh distribution inside each arc,
``taut_margin``, ``target``, ``T``, ``v_max``, ``dM_max`` -- is an NLP parameter or a bound
given at solve time, so one :class:`Transcription` (cached by case, option set, objective,
arc structure and degree) serves all such values.
"""
from __future__ import annotations

import contextlib
import io
import sys
import time
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from ..caching import BoundedCache
from .derivatives import MappedCall, derivative_functions
from .parts import OBJECTIVES, Arc, ArcSolution, Solution, dae_functions, interval_function, radau

#: A cached NLP restarts from its last solution when no number of the problem changed by
#: more than this (relative); otherwise from the initial guess.
RESTART_CHANGE = 0.1

#: IPOPT options used for every solve (tolerances are those the refinement relies on).
IPOPT_OPTIONS = {
    "ipopt.tol": 1e-10,
    "ipopt.constr_viol_tol": 1e-10,
    "ipopt.acceptable_tol": 1e-7,
    "ipopt.acceptable_iter": 5,
    "ipopt.max_iter": 500,
    "ipopt.mu_strategy": "adaptive",
    # MUMPS' automatic column permutation/scaling (7) stalls for minutes on the square KKT
    # systems of long bang/boundary arcs (>= ~250 intervals per arc); plain scaling is fine
    "ipopt.mumps_permuting_scaling": 0,
    # MUMPS' ordering: quasi-dense-aware approximate minimum degree (6) instead of the
    # automatic choice, which picks nested dissection for KKT systems of >= ~300 intervals;
    # on these banded systems QAMD factors faster at large meshes (see bench_optimize.py,
    # scaling) and the same below.  (AMF, 2, is a little faster still but loses accuracy
    # on case 2 'effort' at 673 intervals; turning MUMPS' scaling off costs iterations.)
    "ipopt.mumps_pivot_order": 6,
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
}


#: Extra IPOPT options of every solve: a warm start from the given primal and dual values
#: (zero multipliers from an initial guess) with a small initial barrier parameter.  From
#: a simulated guess this takes about half the iterations of IPOPT's default start (case 1
#: at 100 intervals: 24 instead of 47 for ``time``, 11 instead of 18 for ``effort``); a
#: re-solve from a previous solution takes a few.  Should it fail, the solve is repeated
#: with IPOPT's default start (:attr:`Transcription.cold_solver`, built on first need).
WARM_OPTIONS = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_bound_frac": 1e-9,
    "ipopt.warm_start_slack_bound_push": 1e-9,
    "ipopt.warm_start_slack_bound_frac": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-6,
    "ipopt.mu_init": 1e-4,
}


class _Vector:
    """Named blocks of one symbolic column vector (the NLP's x or p)."""

    def __init__(self, name: str):
        self.name = name
        self.blocks: dict[str, tuple[int, tuple[int, int]]] = {}
        self.size = 0
        self.sym = None

    def alloc(self, name: str, rows: int, cols: int = 1) -> None:
        self.blocks[name] = (self.size, (rows, cols))
        self.size += rows * cols

    def create(self) -> ca.MX:
        self.sym = ca.MX.sym(self.name, self.size)
        return self.sym

    def __getitem__(self, name: str) -> ca.MX:
        off, (r, c) = self.blocks[name]
        return ca.reshape(self.sym[off: off + r * c], r, c)

    def slice(self, name: str) -> slice:
        off, (r, c) = self.blocks[name]
        return slice(off, off + r * c)

    def get(self, vec: np.ndarray, name: str) -> np.ndarray:
        off, (r, c) = self.blocks[name]
        return np.asarray(vec[off: off + r * c]).reshape((r, c), order="F")

    def has(self, name: str) -> bool:
        return name in self.blocks


class _Stack:
    """Named blocks of the constraint vector g."""

    def __init__(self):
        self.blocks: dict[str, tuple[int, int]] = {}
        self.parts: list = []
        self.size = 0

    def add(self, name: str, expr) -> None:
        n = expr.numel()
        self.blocks[name] = (self.size, n)
        self.parts.append(ca.vec(expr))
        self.size += n

    def slice(self, name: str) -> slice:
        off, n = self.blocks[name]
        return slice(off, off + n)

    def has(self, name: str) -> bool:
        return name in self.blocks

    def stack(self):
        return ca.vertcat(*self.parts)


class Transcription:
    """The collocation NLP for one case, option set, objective, arc structure and degree.

    Every interval's equations are one SX function (:func:`interval_function`), mapped over
    the mesh of each arc inside an MX graph: building costs about the same for any number
    of intervals, and the derivatives IPOPT needs are maps of the interval's own
    (``derivatives="assembled"``; ``"sx"`` expands the NLP to SX, ``"mx"`` leaves its
    derivatives to CasADi's AD of the MX graph -- both for comparison).  Build once
    (:func:`transcription` caches it), then :meth:`solve` with the numbers of a problem.
    """

    def __init__(self, case: str, option_key: tuple, objective: str, arcs: Sequence[Arc],
                 degree: int, rate: bool = False, derivatives: str = "assembled"):
        if objective not in OBJECTIVES:
            raise ValueError(objective)
        t_build = time.perf_counter()
        self.case, self.option_key, self.objective = case, option_key, objective
        self.arcs = tuple(arcs)
        self.degree = d = int(degree)
        self.rate = rate
        if rate and any(a.kind not in ("free", "linear") for a in self.arcs):
            raise ValueError("a torque-rate bound needs free torque arcs only")
        F = self.F = dae_functions(case, option_key)
        tau, C, B = radau(d)
        self.tau, self.B = tau, B
        W, P, G = _Vector("w"), _Vector("p"), _Stack()
        self.W, self.P, self.G = W, P, G

        # -- allocation ------------------------------------------------------------------
        P.alloc("phys", F.n_phys)
        P.alloc("Mmax", 1)
        P.alloc("obj_scale", 1)
        if rate:
            P.alloc("dM_max", 1)
        W.alloc("Xinit", 2)
        if objective == "peak":
            W.alloc("peak", 1)
        for ia, arc in enumerate(self.arcs):
            n, nd = arc.intervals, arc.intervals * d
            P.alloc(f"frac{ia}", n)
            W.alloc(f"t{ia}", 1, n)
            W.alloc(f"X{ia}", 2, nd)
            W.alloc(f"S{ia}", 1, nd)
            W.alloc(f"S0_{ia}", 1, n)
            if arc.kind == "free":
                W.alloc(f"U{ia}", 1, n)
            elif arc.kind == "linear":
                W.alloc(f"U{ia}", 1, n + 1)
            elif arc.algebraic_control:
                W.alloc(f"U{ia}", 1, nd)
                W.alloc(f"U0_{ia}", 1, n)
        w, p = W.create(), P.create()

        # -- equations ---------------------------------------------------------------------
        phys, Mmax, scale = P["phys"], P["Mmax"], P["obj_scale"]
        peak = W["peak"] if objective == "peak" else None
        Mb = peak if objective == "peak" else Mmax
        t_arc = ca.MX(0)
        x_prev = W["Xinit"]
        cost = ca.MX(0)
        rate_U, rate_h = [], []
        calls: list[MappedCall] = []
        prev_linear_end = None
        tau_c = ca.DM(tau[1:])
        for ia, arc in enumerate(self.arcs):
            n, nd = arc.intervals, arc.intervals * d
            frac = P[f"frac{ia}"]
            # the times of the interval ends are unknowns: step sizes and the arc duration
            # are linear in them, so every nonlinear equation involves one interval only
            tn = W[f"t{ia}"]
            t0s = ca.horzcat(t_arc, tn[:, : n - 1])
            h = tn - t0s
            D = tn[:, n - 1] - t_arc
            G.add(f"dur{ia}", D)
            if n > 1:   # the mesh inside the arc: h_k proportional to frac_k
                G.add(f"mesh{ia}", h[:, 1:] * frac[: n - 1].T - h[:, : n - 1] * frac[1:].T)
            Xc, Sc, S0 = W[f"X{ia}"], W[f"S{ia}"], W[f"S0_{ia}"]
            starts = ca.horzcat(x_prev, Xc[:, d - 1: nd - 1: d]) if n > 1 else x_prev
            if arc.kind == "free":
                U = W[f"U{ia}"]
                M0 = U
                Mc = ca.reshape(ca.repmat(U, d, 1), 1, nd)
            elif arc.kind == "linear":
                U = W[f"U{ia}"]
                Ua, Ub = U[:, :n], U[:, 1:]
                M0 = Ua
                Mc = ca.reshape(ca.mtimes(1 - tau_c, Ua) + ca.mtimes(tau_c, Ub), 1, nd)
            elif arc.kind in ("upper", "lower"):
                sgn = 1.0 if arc.kind == "upper" else -1.0
                M0 = ca.repmat(sgn * Mb, 1, n)
                Mc = ca.repmat(sgn * Mb, 1, nd)
            else:
                Mc, M0 = W[f"U{ia}"], W[f"U0_{ia}"]
            base = interval_function(case, option_key, d, arc.mode)
            call = MappedCall(base, n, [starts, Xc, Sc, S0, Mc, M0, t0s, h], ca.repmat(phys, 1, n))
            outs = base.map(n)(*call.ins, call.param)
            coll, alg_c, alg_0, taut_c, taut_0, a_c, a_0, guard_c = outs
            used = [("coll", 0), ("alg", 1), ("alg0_", 2), ("taut", 3), ("taut0_", 4)]
            if arc.kind == "speed":
                used += [("acc", 5), ("acc0_", 6)]
            if F.has_guard:
                used += [("guard", 7)]
            for name, j in used:
                G.add(f"{name}{ia}", outs[j])
                call.used[f"{name}{ia}"] = j
            calls.append(call)
            if objective == "peak" and arc.kind in ("free", "linear", "taut", "speed"):
                Mall = W[f"U{ia}"] if arc.kind in ("free", "linear") else ca.horzcat(M0, Mc)
                G.add(f"peak_hi{ia}", Mall - peak)
                G.add(f"peak_lo{ia}", Mall + peak)
            if objective == "effort":
                if arc.kind == "free":
                    cost += ca.dot(U * U, h)
                elif arc.kind == "linear":
                    cost += ca.dot((Ua * Ua + Ua * Ub + Ub * Ub) / 3, h)
                elif arc.kind in ("upper", "lower"):
                    cost += D * Mb**2
                else:
                    Md = ca.reshape(Mc, d, n)
                    cost += ca.dot(ca.mtimes(ca.DM(B).T, Md * Md), h)
            if arc.kind == "free":
                rate_U.append(U)
                rate_h.append(h)
            if arc.kind == "linear":
                if rate:   # |dM/dt| <= dM_max, written without dividing by h
                    G.add(f"rate_hi{ia}", (Ub - Ua) - P["dM_max"] * h)
                    G.add(f"rate_lo{ia}", (Ub - Ua) + P["dM_max"] * h)
                if prev_linear_end is not None:   # the torque stays continuous
                    G.add(f"cont{ia}", U[:, 0] - prev_linear_end)
                prev_linear_end = U[:, n]
            else:
                prev_linear_end = None
            # mode change at the junction to the next arc: the mode guard vanishes there
            if ia + 1 < len(self.arcs) and self.arcs[ia + 1].mode != arc.mode:
                if not F.has_guard:
                    raise ValueError("mode change in a model without a mode guard")
                pj = F.p_matrix(phys, ca.MX(0), arc.mode, 1)
                G.add(f"junction{ia}", F.point(tn[:, n - 1], Xc[:, nd - 1], Sc[:, nd - 1], pj)[4])
            x_prev = Xc[:, nd - 1]
            t_arc = tn[:, n - 1]

        if rate and rate_U:
            U_all, h_all = ca.horzcat(*rate_U), ca.horzcat(*rate_h)
            if U_all.shape[1] > 1:
                N = U_all.shape[1]
                dU = U_all[:, 1:] - U_all[:, : N - 1]
                hm = 0.5 * (h_all[:, 1:] + h_all[:, : N - 1])
                G.add("rate_hi", dU - P["dM_max"] * hm)
                G.add("rate_lo", dU + P["dM_max"] * hm)
        if objective == "time":
            f = t_arc / scale
        elif objective == "effort":
            f = cost / scale
        else:
            f = peak / scale
        g = G.stack()
        self.nw, self.ng, self.np = W.size, G.size, P.size
        nlp = {"x": w, "f": f, "g": g, "p": p}
        #: derivatives: ``assembled`` (default) -- Jacobian and Hessian from the mapped SX
        #: derivatives of one interval (:mod:`winchocp.ocp_derivatives`); ``sx`` -- the
        #: NLP expanded to SX; ``mx`` -- CasADi's derivatives of the mapped MX graph
        self.derivatives = derivatives
        self._nlp = nlp
        self._solver_opts = dict(IPOPT_OPTIONS, expand=derivatives == "sx")
        if derivatives == "assembled":
            jac_g, hess = derivative_functions(w, p, f, G, calls)
            self._solver_opts.update(jac_g=jac_g, hess_lag=hess)
        elif derivatives != "mx" and derivatives != "sx":
            raise ValueError(f"derivatives {derivatives!r}")
        self.solver = ca.nlpsol(f"ocp_{case}_{objective}", "ipopt", nlp,
                                dict(self._solver_opts, **WARM_OPTIONS))
        self._cold_solver = None
        #: (problem numbers, mesh fractions, solution) of the last successful solve
        self._last: tuple[np.ndarray, np.ndarray, Solution] | None = None
        self.build_s = time.perf_counter() - t_build

    # -- numbers of a problem -----------------------------------------------------------------
    def bounds(self, prob: Mapping[str, Any]) -> tuple:
        """lbw, ubw, lbg, ubg for a problem dict (keys: see :class:`winchocp.optimize.Problem`)."""
        W, G = self.W, self.G
        inf = np.inf
        lbw, ubw = np.full(self.nw, -inf), np.full(self.nw, inf)
        lbg, ubg = np.zeros(self.ng), np.zeros(self.ng)
        Mmax = prob["Mmax"]
        lbw[W.slice("Xinit")] = ubw[W.slice("Xinit")] = [prob["x0"], prob["v0"]]
        vmax = prob.get("v_max") or inf
        margin = prob["taut_margin"]
        xlo, xhi = prob["x_lo"], prob["x_hi"]
        if self.objective == "peak":
            lbw[W.slice("peak")], ubw[W.slice("peak")] = 0.0, Mmax
        for ia, arc in enumerate(self.arcs):
            nd = arc.intervals * self.degree
            s = G.slice(f"dur{ia}")
            lbg[s], ubg[s] = prob["d_min"], prob["d_max"]
            s = W.slice(f"t{ia}")
            lbw[s], ubw[s] = 0.0, inf
            s = W.slice(f"X{ia}")
            lbw[s], ubw[s] = np.tile([xlo, -vmax], nd), np.tile([xhi, vmax], nd)
            for name in (f"U{ia}", f"U0_{ia}"):
                if W.has(name):
                    s = W.slice(name)
                    lbw[s], ubw[s] = -Mmax, Mmax
            for name in (f"taut{ia}", f"taut0_{ia}"):
                s = G.slice(name)
                lbg[s] = margin
                ubg[s] = margin if arc.kind == "taut" else inf
            if G.has(f"guard{ia}"):
                s = G.slice(f"guard{ia}")
                lbg[s], ubg[s] = (-inf, 0.0) if arc.mode == 0 else (0.0, inf)
            if G.has(f"peak_hi{ia}"):
                s = G.slice(f"peak_hi{ia}")
                lbg[s], ubg[s] = -inf, 0.0
                s = G.slice(f"peak_lo{ia}")
                lbg[s], ubg[s] = 0.0, inf
            if G.has(f"rate_hi{ia}"):
                s = G.slice(f"rate_hi{ia}")
                lbg[s], ubg[s] = -inf, 0.0
                s = G.slice(f"rate_lo{ia}")
                lbg[s], ubg[s] = 0.0, inf
        # terminal state
        s = W.slice(f"X{len(self.arcs) - 1}")
        lbw[s.stop - 2: s.stop] = ubw[s.stop - 2: s.stop] = [prob["target"], 0.0]
        if G.has("rate_hi"):
            s = G.slice("rate_hi")
            lbg[s], ubg[s] = -inf, 0.0
            s = G.slice("rate_lo")
            lbg[s], ubg[s] = 0.0, inf
        if self.objective != "time":
            s = W.slice(f"t{len(self.arcs) - 1}")
            lbw[s.stop - 1] = ubw[s.stop - 1] = prob["T"]
        return lbw, ubw, lbg, ubg

    def parameters(self, prob: Mapping[str, Any], fracs: Sequence[np.ndarray]) -> np.ndarray:
        p = np.zeros(self.np)
        p[self.P.slice("phys")] = prob["phys"]
        p[self.P.slice("Mmax")] = prob["Mmax"]
        p[self.P.slice("obj_scale")] = prob["obj_scale"]
        if self.P.has("dM_max"):
            p[self.P.slice("dM_max")] = prob["dM_max"]
        for ia, fr in enumerate(fracs):
            fr = np.asarray(fr, float)
            p[self.P.slice(f"frac{ia}")] = fr / fr.sum()
        return p

    def _tension(self, t, x, v, M, mode, prob) -> np.ndarray:
        F = self.F
        P = np.tile(np.append(np.asarray(prob["phys"], float), float(mode))[:, None], (1, t.size))
        P[F.i_M, :] = M
        return np.asarray(F.tension.map(t.size)(t[None, :], np.vstack([x, v]), 0.0, P)).ravel()

    def initial(self, guess, durations: Sequence[float], fracs: Sequence[np.ndarray],
                prob: Mapping[str, Any]) -> np.ndarray:
        """An initial point from ``guess(t) -> (x, v, S, M)`` sampled at every node; the
        tensions are made consistent with the sampled states and torques."""
        W = self.W
        w0 = np.zeros(self.nw)
        w0[W.slice("Xinit")] = [prob["x0"], prob["v0"]]
        t_arc = 0.0
        tau = self.tau
        d = self.degree
        Mb = prob["Mmax"]
        if self.objective == "peak":
            Mb = float(prob.get("peak_guess", prob["Mmax"]))
            w0[W.slice("peak")] = Mb
        for ia, arc in enumerate(self.arcs):
            n = arc.intervals
            fr = np.asarray(fracs[ia], float)
            fr = fr / fr.sum()
            Dur = float(durations[ia])
            b = t_arc + Dur * np.concatenate([[0.0], np.cumsum(fr)])
            h = np.diff(b)
            tc = (b[:-1, None] + h[:, None] * tau[None, 1:]).ravel()
            t0s = b[:-1]
            xc, vc, _, Mc_ = guess(tc)
            x0s, v0s, _, M0_ = guess(t0s)
            if arc.kind == "free":
                U = np.clip(guess(0.5 * (b[:-1] + b[1:]))[3], -Mb, Mb)
                w0[W.slice(f"U{ia}")] = U
                Mc_, M0_ = np.repeat(U, d), U
            elif arc.kind == "linear":
                U = np.clip(guess(b)[3], -Mb, Mb)
                w0[W.slice(f"U{ia}")] = U
                Mc_ = (U[:-1, None] * (1 - tau[None, 1:]) + U[1:, None] * tau[None, 1:]).ravel()
                M0_ = U[:-1]
            elif arc.kind in ("upper", "lower"):
                sgn = 1.0 if arc.kind == "upper" else -1.0
                Mc_, M0_ = np.full(n * d, sgn * Mb), np.full(n, sgn * Mb)
            else:
                Mc_, M0_ = np.clip(Mc_, -Mb, Mb), np.clip(M0_, -Mb, Mb)
                w0[W.slice(f"U{ia}")] = Mc_
                w0[W.slice(f"U0_{ia}")] = M0_
            w0[W.slice(f"t{ia}")] = b[1:]
            w0[W.slice(f"X{ia}")] = np.column_stack([xc, vc]).ravel()
            w0[W.slice(f"S{ia}")] = self._tension(tc, xc, vc, Mc_, arc.mode, prob)
            w0[W.slice(f"S0_{ia}")] = self._tension(t0s, x0s, v0s, M0_, arc.mode, prob)
            t_arc += Dur
        return w0

    @staticmethod
    def _numbers(prob: Mapping[str, Any]) -> np.ndarray:
        keys = ("Mmax", "x0", "v0", "taut_margin", "target", "T", "v_max", "dM_max")
        vals = [np.nan if prob.get(k) is None else float(prob[k]) for k in keys]
        return np.concatenate([vals, np.asarray(prob["phys"], float)])

    def restart_point(self, prob: Mapping[str, Any], rel: float = RESTART_CHANGE) -> "Solution | None":
        """The last solution of this NLP if it was solved for numbers within ``rel``
        (relative) of ``prob``'s: a starting point for IPOPT closer than any guess (a
        re-solve after a small parameter change); None otherwise."""
        if self._last is None:
            return None
        old, _, sol = self._last
        new = self._numbers(prob)
        if not np.array_equal(np.isnan(old), np.isnan(new)):
            return None
        ok = ~np.isnan(new)
        change = np.abs(new[ok] - old[ok]) / np.maximum(np.abs(old[ok]), 1e-3)
        return sol if change.size == 0 or change.max() <= rel else None

    def same_problem(self, prob: Mapping[str, Any], fracs: Sequence[np.ndarray]) -> "Solution | None":
        """The last solution if it was solved for exactly these numbers on exactly this mesh:
        a repeated call then returns the same answer, bit for bit, without a solve (a restart
        from it would wander within the tolerance: 7774.896288 then 7774.896325 for case 1
        ``effort``; an audit)."""
        if self._last is None:
            return None
        old, old_fracs, sol = self._last
        new = self._numbers(prob)
        flat = _flat(fracs)
        same = (np.array_equal(old, new, equal_nan=True) and old_fracs.shape == flat.shape
                and np.array_equal(old_fracs, flat))
        return sol if same else None

    @property
    def cold_solver(self):
        """The same NLP with IPOPT's default starting point (a fallback), built lazily."""
        if self._cold_solver is None:
            self._cold_solver = ca.nlpsol(f"ocp_{self.case}_{self.objective}_cold", "ipopt",
                                          self._nlp, self._solver_opts)
        return self._cold_solver

    def solve(self, prob: Mapping[str, Any], fracs: Sequence[np.ndarray], w0: np.ndarray,
              warm: "Solution | None" = None) -> Solution:
        """Solve for the numbers in ``prob`` from ``w0``; ``warm``: a solution of this same
        NLP whose multipliers start IPOPT too (a re-solve).  A failed solve is repeated
        from ``w0`` with IPOPT's default start."""
        lbw, ubw, lbg, ubg = self.bounds(prob)
        p = self.parameters(prob, fracs)
        w0 = np.clip(w0, lbw, ubw)
        args = dict(x0=w0, p=p, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
        if warm is not None and warm.w.size == self.nw:
            args.update(x0=np.clip(warm.w, lbw, ubw), lam_x0=warm.lam_x, lam_g0=warm.lam_g)
        t_s = time.perf_counter()
        solver = self.solver
        res = _call_quietly(solver, **args)
        iterations = int(solver.stats().get("iter_count", 0))
        if not solver.stats().get("success", False):
            solver = self.cold_solver
            res = _call_quietly(solver, x0=w0, p=p, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
            iterations += int(solver.stats().get("iter_count", 0))
        solve_s = time.perf_counter() - t_s
        stats = solver.stats()
        w = np.asarray(res["x"]).ravel()
        lam_g = np.asarray(res["lam_g"]).ravel()
        lam_x = np.asarray(res["lam_x"]).ravel()
        arcs = self.unpack(w, fracs, prob)
        f = float(res["f"]) * prob["obj_scale"]
        if self.objective == "time":
            f = arcs[-1].t_end
        out = Solution(status=stats.get("return_status", "unknown"),
                       success=bool(stats.get("success", False)),
                       iterations=iterations, solve_s=solve_s,
                       objective=f, arcs=arcs, w=w, lam_g=lam_g, lam_x=lam_x,
                       peak=float(w[self.W.slice("peak")][0]) if self.objective == "peak" else None)
        if out.success:
            self._last = (self._numbers(prob), _flat(fracs), out)
        return out

    def unpack(self, w: np.ndarray, fracs, prob) -> list[ArcSolution]:
        W, d, F, tau = self.W, self.degree, self.F, self.tau
        out = []
        t_arc = 0.0
        x_prev = W.get(w, "Xinit")
        Mb = float(W.get(w, "peak")[0, 0]) if self.objective == "peak" else prob["Mmax"]
        for ia, arc in enumerate(self.arcs):
            n = arc.intervals
            fr = np.asarray(fracs[ia], float)
            fr = fr / fr.sum()
            Dur = float(W.get(w, f"t{ia}")[0, -1]) - t_arc
            Xc = W.get(w, f"X{ia}")
            Xall = np.hstack([x_prev, Xc])
            Sc = W.get(w, f"S{ia}").reshape(n, d)
            S0 = W.get(w, f"S0_{ia}").reshape(n, 1)
            if arc.kind == "free":
                Mn = np.repeat(W.get(w, f"U{ia}").reshape(n, 1), d + 1, axis=1)
            elif arc.kind == "linear":
                U = W.get(w, f"U{ia}").ravel()
                Mn = U[:-1, None] * (1 - tau[None, :]) + U[1:, None] * tau[None, :]
            elif arc.kind in ("upper", "lower"):
                Mn = np.full((n, d + 1), Mb if arc.kind == "upper" else -Mb)
            else:
                Mn = np.hstack([W.get(w, f"U0_{ia}").reshape(n, 1),
                                W.get(w, f"U{ia}").reshape(n, d)])
            sol = ArcSolution(arc=arc, t0=t_arc, duration=Dur, frac=fr, X=Xall,
                              S=np.hstack([S0, Sc]), M=Mn, taut=np.zeros((n, d + 1)))
            tn = sol.node_times(tau).ravel()
            xs = sol.node_states(d).reshape(2, -1)
            pm = np.tile(np.asarray(prob["phys"], float)[:, None], (1, tn.size))
            pm[F.i_M, :] = Mn.ravel()
            pm = np.vstack([pm, np.full((1, tn.size), arc.mode)])
            taut = np.asarray(F.point.map(tn.size)(tn[None, :], xs, sol.S.ravel()[None, :], pm)[2])
            sol.taut = taut.reshape(n, d + 1)
            out.append(sol)
            x_prev = Xc[:, -1:]
            t_arc += Dur
        return out


def _flat(fracs: Sequence[np.ndarray]) -> np.ndarray:
    """The mesh fractions of all arcs as one vector."""
    return np.concatenate([np.asarray(f, float).ravel() for f in fracs])


def _call_quietly(solver: ca.Function, **args) -> dict:
    """``solver(**args)`` without CasADi's warning that the NLP has more equality
    constraints than unknowns: a structured NLP whose arcs all carry a bound or boundary
    torque is square up to dependent terminal conditions, by construction.  Anything else
    CasADi prints goes on to stderr."""
    sink = io.StringIO()
    with contextlib.redirect_stderr(sink), contextlib.redirect_stdout(sink):
        res = solver(**args)
    for line in sink.getvalue().splitlines():
        if line.strip() and "NLP is overconstrained" not in line:
            print(line, file=sys.stderr)
    return res


#: NLPs by structure and mesh (a refinement study builds one per mesh)
_CACHE = BoundedCache("NLPs", 64)


def transcription(case: str, option_key: tuple, objective: str, arcs: Sequence[Arc],
                  degree: int, rate: bool = False) -> Transcription:
    """The cached :class:`Transcription` for this structure (built on first use)."""
    key = (case, option_key, objective, tuple(arcs), int(degree), bool(rate))
    tr = _CACHE.get(key)
    if tr is None:
        tr = _CACHE.put(key, Transcription(case, option_key, objective, arcs, degree, rate))
    return tr


def cache_info() -> dict:
    """Number of cached NLPs."""
    return {"entries": len(_CACHE)}


def clear_cache() -> None:
    """Forget the cached NLPs (:func:`winchocp.caching.clear_caches` forgets every cache)."""
    _CACHE.clear()
