"""Direct collocation (Radau IIA) of the winch DAEs for optimal control.

The transcription is built from the model's own symbolic DAE (``dae.ode`` and ``dae.alg``):
no equation of motion is restated here.  The torque ``M`` is put into the ``M`` slot of the
DAE parameter vector, and the rope tension ``S`` is an algebraic unknown at every Radau
collocation point -- and at the start of every interval, where the interval's torque begins
to act, so that the taut-rope constraint S/ms >= taut_margin (the model's ``taut`` output)
also holds at the step of a piecewise-constant torque.

A problem is a sequence of *arcs* (:class:`~winchocp.ocp.parts.Arc`).  Each arc has a model
mode (case 2: 0 ground, 1 hanging), a number of collocation intervals, a free duration and a
*kind* that says how the torque is represented on it (:mod:`winchocp.ocp.arcs`: ``free``
piecewise constant, ``linear`` continuous piecewise linear, ``upper``/``lower`` at the
bound, ``taut``/``speed`` on a boundary arc of the taut-rope constraint or the speed bound,
the torque algebraic).  The arc kinds write their own torque unknowns, torque expressions,
effort, peak and rate constraints; this module writes what every arc shares: the mesh, the
collocation and algebraic equations, the path constraints and the junctions.

The first solve has one ``free`` arc per mode; once its arc structure is detected the arcs
become phases of their own whose durations -- the switching times -- are unknowns (see
:mod:`winchocp.ocp.driver`).  A model with two modes changes mode where its mode guard
vanishes, imposed at the junction of the two phases.

The equations of one interval are a single SX function mapped over each arc's mesh inside
an MX graph, and so are its Jacobian and the Hessian of its Lagrangian, whose nonzeros are
placed into the NLP's by constant sparse matrices (:mod:`winchocp.ocp.derivatives`): the
build takes about the same time for any mesh and IPOPT evaluates SX code.  Interval end
times are unknowns tied to the arc durations by linear constraints, so every nonlinear
equation involves one interval only and the KKT matrix stays banded.  Everything that is a
number of the problem -- physical parameters, ``Mmax``, the mesh distribution inside each
arc, ``taut_margin``, ``target``, ``T``, ``v_max``, ``dM_max`` -- is an NLP parameter or a
bound given at solve time (:mod:`winchocp.ocp.bounds`), so one :class:`Transcription`
(cached by case, option set, objective, arc structure and degree) serves all such values.
"""
from __future__ import annotations

import time
from dataclasses import replace
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from ..caching import BoundedCache
from ..numerics import captured_stderr
from .arcs import ArcSymbols, TorqueChain
from .blocks import ConstraintStack, NamedVector
from .bounds import nlp_bounds, nlp_parameters
from .derivatives import MappedCall, derivative_functions
from .initial import initial_point
from .parts import OBJECTIVES, Arc, ArcSolution, Solution, dae_functions, interval_function, radau
from .restart import RESTART_CHANGE, RestartMemory
from .unpack import unpack_solution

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

#: IPOPT options of the polish of a solution (:meth:`Transcription.polish`): a warm start from
#: its primal-dual point, hardly pushed off its active bounds, with the barrier parameter
#: driven from 1e-12 to 1e-16 -- below IPOPT's floor mu_min = 1e-11 of the solves, where the
#: barrier terms of the bounds next to active ones still carry part of the multipliers (at
#: the end of case 1's ``effort`` hoist the bounds x <= l take 1.4e-4 of the target's
#: multiplier; polished, the envelope derivatives agree with those of a solve at tol 1e-14 to
#: 3e-9).  It takes 3-5 iterations.
POLISH_OPTIONS = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-12,
    "ipopt.warm_start_bound_frac": 1e-12,
    "ipopt.warm_start_slack_bound_push": 1e-12,
    "ipopt.warm_start_slack_bound_frac": 1e-12,
    "ipopt.warm_start_mult_bound_push": 1e-12,
    "ipopt.mu_init": 1e-12,
    "ipopt.mu_min": 1e-16,
    "ipopt.tol": 1e-13,
    "ipopt.acceptable_tol": 1e-11,
    "ipopt.acceptable_iter": 3,
}


#: outputs of :func:`~winchocp.ocp.parts.interval_function` that are equations on every arc
#: -> name of their constraint block (the arc's index appended)
SHARED_OUTPUTS = {"coll": "coll", "alg": "alg", "alg0": "alg0_", "taut": "taut", "taut0": "taut0_"}
#: block names of the outputs an arc kind or a mode guard adds
EXTRA_OUTPUTS = {"acc": "acc", "acc0": "acc0_", "guard": "guard"}


class Transcription:
    """The collocation NLP for one case, option set, objective, arc structure and degree.

    Every interval's equations are one SX function (:func:`~winchocp.ocp.parts.interval_function`),
    mapped over the mesh of each arc inside an MX graph: building costs about the same for
    any number of intervals, and the derivatives IPOPT needs are maps of the interval's own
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
        self.degree = int(degree)
        self.rate = rate
        if rate and not all(a.spec.interior for a in self.arcs):
            raise ValueError("a torque-rate bound needs free torque arcs only")
        self.F = dae_functions(case, option_key)
        self.tau, _C, self.B = radau(self.degree)
        self.W, self.P, self.G = NamedVector("w"), NamedVector("p"), ConstraintStack()
        self._allocate()
        w, p = self.W.create(), self.P.create()
        f, calls = self._equations()
        self.nw, self.ng, self.np = self.W.size, self.G.size, self.P.size
        self._build_solver(w, p, f, calls, derivatives)
        #: the last successful solve (:meth:`restart_point`, :meth:`same_problem`)
        self.memory = RestartMemory()
        self.build_s = time.perf_counter() - t_build

    # -- the NLP ----------------------------------------------------------------------------
    def _allocate(self) -> None:
        """The blocks of the unknowns and the parameters."""
        W, P, d = self.W, self.P, self.degree
        P.alloc("phys", self.F.n_phys)
        P.alloc("Mmax", 1)
        P.alloc("obj_scale", 1)
        if self.rate:
            P.alloc("dM_max", 1)
        W.alloc("Xinit", 2)
        if self.objective == "peak":
            W.alloc("peak", 1)
        for ia, arc in enumerate(self.arcs):
            n, nd = arc.intervals, arc.intervals * d
            P.alloc(f"frac{ia}", n)
            W.alloc(f"t{ia}", 1, n)
            W.alloc(f"X{ia}", 2, nd)
            W.alloc(f"S{ia}", 1, nd)
            W.alloc(f"S0_{ia}", 1, n)
            arc.spec.allocate(W, ia, n, d)

    def _equations(self) -> tuple[ca.MX, list[MappedCall]]:
        """The constraints (into ``self.G``), arc by arc, and the objective; returns the
        objective and the mapped interval calls (for the assembled derivatives)."""
        W, P, G = self.W, self.P, self.G
        phys, Mmax, scale = P["phys"], P["Mmax"], P["obj_scale"]
        peak = W["peak"] if self.objective == "peak" else None
        Mb = peak if self.objective == "peak" else Mmax
        t_arc = ca.MX(0)
        x_prev = W["Xinit"]
        cost = ca.MX(0)
        chain = TorqueChain()
        calls: list[MappedCall] = []
        for ia, arc in enumerate(self.arcs):
            t_arc, x_prev, effort = self._arc_equations(ia, arc, t_arc, x_prev, phys, Mb, peak, chain, calls)
            if self.objective == "effort":
                cost += effort
        if self.rate:
            chain.add_step_rate_constraints(G, P)
        if self.objective == "time":
            return t_arc / scale, calls
        if self.objective == "effort":
            return cost / scale, calls
        return peak / scale, calls

    def _arc_equations(self, ia: int, arc: Arc, t_arc, x_prev, phys, Mb, peak, chain: TorqueChain,
                       calls: list) -> tuple:
        """The constraints of arc ``ia``, which starts at time ``t_arc`` in state ``x_prev``
        (MX): its mesh, the mapped interval equations, its torque's constraints (by its
        kind) and the junction to the next arc.  Returns the arc's end time and state and
        its share of the effort (None unless the objective is ``effort``)."""
        W, P, G, d = self.W, self.P, self.G, self.degree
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
        kind = arc.spec
        sym = ArcSymbols(ia=ia, n=n, d=d, W=W, P=P, h=h, D=D, Mb=Mb, tau=self.tau, B=self.B, rate=self.rate)
        torque = kind.torque(sym)
        base = interval_function(self.case, self.option_key, d, arc.mode)
        call = MappedCall(base, n, [starts, Xc, Sc, S0, torque.Mc, torque.M0, t0s, h], ca.repmat(phys, 1, n))
        outs = base.map(n)(*call.ins, call.param)
        used = dict(SHARED_OUTPUTS)
        used.update({out: EXTRA_OUTPUTS[out] for out in kind.extra_outputs})
        if self.F.has_guard:
            used["guard"] = EXTRA_OUTPUTS["guard"]
        for out, block in used.items():
            j = base.index_out(out)
            G.add(f"{block}{ia}", outs[j])
            call.used[f"{block}{ia}"] = j
        calls.append(call)
        if peak is not None:
            bounded = kind.peak_torques(sym, torque)
            if bounded is not None:
                G.add(f"peak_hi{ia}", bounded - peak)
                G.add(f"peak_lo{ia}", bounded + peak)
        effort = kind.effort(sym, torque) if self.objective == "effort" else None
        kind.add_torque_constraints(G, sym, torque, chain)
        # mode change at the junction to the next arc: the mode guard vanishes there
        if ia + 1 < len(self.arcs) and self.arcs[ia + 1].mode != arc.mode:
            if not self.F.has_guard:
                raise ValueError("mode change in a model without a mode guard")
            pj = self.F.p_matrix(phys, ca.MX(0), arc.mode, 1)
            G.add(f"junction{ia}", self.F.point(tn[:, n - 1], Xc[:, nd - 1], Sc[:, nd - 1], pj)[4])
        return tn[:, n - 1], Xc[:, nd - 1], effort

    def _build_solver(self, w, p, f, calls: list, derivatives: str) -> None:
        """IPOPT on the NLP, with the assembled derivatives (or CasADi's, for comparison)."""
        nlp = {"x": w, "f": f, "g": self.G.stack(), "p": p}
        #: derivatives: ``assembled`` (default) -- Jacobian and Hessian from the mapped SX
        #: derivatives of one interval (:mod:`winchocp.ocp.derivatives`); ``sx`` -- the
        #: NLP expanded to SX; ``mx`` -- CasADi's derivatives of the mapped MX graph
        self.derivatives = derivatives
        self._nlp = nlp
        self._solver_opts = dict(IPOPT_OPTIONS, expand=derivatives == "sx")
        if derivatives == "assembled":
            jac_g, hess = derivative_functions(w, p, f, self.G, calls)
            self._solver_opts.update(jac_g=jac_g, hess_lag=hess)
        elif derivatives != "mx" and derivatives != "sx":
            raise ValueError(f"derivatives {derivatives!r}")
        self.solver = ca.nlpsol(f"ocp_{self.case}_{self.objective}", "ipopt", nlp,
                                dict(self._solver_opts, **WARM_OPTIONS))
        self._cold_solver = None
        self._polish_solver = None

    @property
    def cold_solver(self):
        """The same NLP with IPOPT's default starting point (a fallback), built lazily."""
        if self._cold_solver is None:
            self._cold_solver = ca.nlpsol(f"ocp_{self.case}_{self.objective}_cold", "ipopt",
                                          self._nlp, self._solver_opts)
        return self._cold_solver

    # -- numbers of a problem -------------------------------------------------------------
    def bounds(self, prob: Mapping[str, Any]) -> tuple:
        """lbw, ubw, lbg, ubg for a problem dict (:func:`~winchocp.ocp.bounds.nlp_bounds`)."""
        return nlp_bounds(self, prob)

    def parameters(self, prob: Mapping[str, Any], fracs: Sequence[np.ndarray]) -> np.ndarray:
        """The NLP's parameter vector (:func:`~winchocp.ocp.bounds.nlp_parameters`)."""
        return nlp_parameters(self, prob, fracs)

    def initial(self, guess, durations: Sequence[float], fracs: Sequence[np.ndarray],
                prob: Mapping[str, Any]) -> np.ndarray:
        """An initial point from ``guess(t) -> (x, v, S, M)`` (:func:`~winchocp.ocp.initial.initial_point`)."""
        return initial_point(self, guess, durations, fracs, prob)

    def unpack(self, w: np.ndarray, fracs, prob) -> list[ArcSolution]:
        """The arcs of a solution (:func:`~winchocp.ocp.unpack.unpack_solution`)."""
        return unpack_solution(self, w, fracs, prob)

    def restart_point(self, prob: Mapping[str, Any], rel: float = RESTART_CHANGE) -> Solution | None:
        """The last solution if solved for numbers within ``rel`` of ``prob``'s, else None
        (:meth:`~winchocp.ocp.restart.RestartMemory.restart_point`)."""
        return self.memory.restart_point(prob, rel)

    def same_problem(self, prob: Mapping[str, Any], fracs: Sequence[np.ndarray]) -> Solution | None:
        """The last solution if solved for exactly these numbers on this mesh, else None
        (:meth:`~winchocp.ocp.restart.RestartMemory.same_problem`)."""
        return self.memory.same_problem(prob, fracs)

    # -- solving --------------------------------------------------------------------------
    def solve(self, prob: Mapping[str, Any], fracs: Sequence[np.ndarray], w0: np.ndarray,
              warm: Solution | None = None) -> Solution:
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
        lam_p = np.asarray(res["lam_p"]).ravel()
        arcs = self.unpack(w, fracs, prob)
        f = float(res["f"]) * prob["obj_scale"]
        if self.objective == "time":
            f = arcs[-1].t_end
        out = Solution(status=stats.get("return_status", "unknown"),
                       success=bool(stats.get("success", False)),
                       iterations=iterations, solve_s=solve_s,
                       objective=f, arcs=arcs, w=w, lam_g=lam_g, lam_x=lam_x, lam_p=lam_p,
                       peak=float(w[self.W.slice("peak")][0]) if self.objective == "peak" else None)
        if out.success:
            self.memory.remember(prob, fracs, out)
        return out

    def polish(self, prob: Mapping[str, Any], fracs: Sequence[np.ndarray], sol: Solution) -> Solution | None:
        """``sol`` (a solution of this NLP for ``prob`` on ``fracs``) re-solved from its
        primal-dual point with :data:`POLISH_OPTIONS`, for its multipliers: the unknowns,
        multipliers, status, iterations and time (s) are the polished ones, the objective
        and arcs ``sol``'s; None where IPOPT does not succeed.  Not remembered for restarts
        (a repeated call still returns ``sol`` itself)."""
        if self._polish_solver is None:
            self._polish_solver = ca.nlpsol(f"ocp_{self.case}_{self.objective}_polish", "ipopt", self._nlp,
                                            dict(self._solver_opts, **POLISH_OPTIONS))
        lbw, ubw, lbg, ubg = self.bounds(prob)
        t_s = time.perf_counter()
        res = _call_quietly(self._polish_solver, x0=np.clip(sol.w, lbw, ubw), lam_x0=sol.lam_x, lam_g0=sol.lam_g,
                            p=self.parameters(prob, fracs), lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
        stats = self._polish_solver.stats()
        if not stats.get("success", False):
            return None
        vec = {name: np.asarray(res[name]).ravel() for name in ("x", "lam_g", "lam_x", "lam_p")}
        return replace(sol, status=stats.get("return_status", "unknown"), iterations=int(stats.get("iter_count", 0)),
                       solve_s=time.perf_counter() - t_s, w=vec["x"], lam_g=vec["lam_g"], lam_x=vec["lam_x"],
                       lam_p=vec["lam_p"])


def _call_quietly(solver: ca.Function, **args) -> dict:
    """``solver(**args)`` without CasADi's warning that the NLP has more equality
    constraints than unknowns: a structured NLP whose arcs all carry a bound or boundary
    torque is square up to dependent terminal conditions, by construction.  Anything else
    CasADi prints goes on to stderr (and into the error, should the call raise)."""
    with captured_stderr(drop=("NLP is overconstrained",), replay=True, stdout=True, source="CasADi"):
        return solver(**args)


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
