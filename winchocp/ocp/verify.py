"""Verification of an optimal hoist: re-simulation of the optimal control with IDAS.

The control is replayed as it is: a piecewise-constant or linear torque on interior arcs,
the bound torque on bang arcs, and on boundary arcs the torque that holds the constraint
active (S/ms = taut_margin, or a = 0 on a speed bound), an algebraic unknown of the DAE.
A piecewise-constant replay of a boundary arc would let the rope go slack, which is why this
does not go through :func:`winchocp.simulate` (whose torque is piecewise constant).
"""
from __future__ import annotations

import math
import casadi as ca
import numpy as np

from ..caching import memoized
from ..numerics import IDAS, buffered, captured_stderr, integrator
from .parts import Solution, dae_functions

VERIFY_SUBSTEPS = 8


# ---------------------------------------------------------------------------------------
# verification by re-simulation with IDAS
# ---------------------------------------------------------------------------------------
#: IDAS tolerances of the verification (tighter than a simulation's default: the hoist is
#: open-loop unstable -- the gravity torque falls as rope is wound -- and integration errors
#: are amplified by up to exp(sqrt(g rho / (m + Mb/2)) T) in case 1).
VERIFY_RTOL = 1e-13
#: looser tolerances tried in turn if IDAS fails at the tight one (e.g. its consistent-
#: initialisation line search cannot reduce a residual already at round-off)
VERIFY_FALLBACK = (1e-12, 1e-11, 1e-10)
#: IDAS steps allowed per output interval of a re-simulated span (a span takes a few
#: thousand at most); where the tight tolerance cannot be held (a span starting at zero
#: tension) the attempt ends there and the next tolerance is tried, instead of spending
#: 500,000 steps (case 1 time on one uniform mesh: 89 s, nearly all of it in that attempt)
VERIFY_STEPS = 20000


def _problem(case: str, option_key: tuple, kind: str) -> dict:
    """The DAE of one re-simulated span in normalised time, t = tk + hk tau, tau in [0, 1],
    for integrator ``kind``: ``fixed`` (the torque given in p), ``linear`` (a ramp from M0
    to M1), ``taut``/``speed`` (the torque an algebraic unknown fixed by S/ms = margin,
    resp. a = 0).

    The states are x, v and, as in the simulator, the work of the torque over the span,
    W = integral of M omega dt from 0.  W is there for its error control: it starts at 0 at
    every restart and grows at M omega, hundreds of times faster than x, so its absolute
    tolerance holds the first steps after a restart far tighter than the relative one on x.
    Without it IDAS lets through local errors of ~1e-12 m per torque step, which the
    open-loop instability of the hoist amplifies: case 1 ``effort`` over 15 s (800 steps)
    would be re-simulated 2.3e-6 m off target, where the replayed control's true error (a
    closed form) is 4.36e-8 m; with W the re-simulation ends 9e-9 m from that.
    """
    F = dae_functions(case, option_key)
    dae = F.dae
    tau, tk, hk = ca.SX.sym("tau"), ca.SX.sym("tk"), ca.SX.sym("hk")

    def sub(e):
        return ca.substitute(e, dae.t, tk + hk * tau)

    work = ca.SX.sym("W")
    ode, alg = ca.vertcat(hk * sub(dae.ode), hk * sub(dae.outputs["power"])), sub(dae.alg)
    span = dict(dae=dae, F=F, tau=tau, tk=tk, hk=hk, sub=sub, ode=ode, alg=alg)
    return {"t": tau, "x": ca.vertcat(dae.x, work), **_TORQUES[kind](**span)}


def _given_torque(dae, F, tau, tk, hk, sub, ode, alg) -> dict:
    return {"z": dae.z, "p": ca.vertcat(dae.p, tk, hk), "ode": ode, "alg": alg}


def _ramp(dae, F, tau, tk, hk, sub, ode, alg) -> dict:
    M = dae.p[F.i_M]
    rest = [dae.p[i] for i in range(dae.p.numel()) if i != F.i_M]
    M0, M1 = ca.SX.sym("M0"), ca.SX.sym("M1")
    ramp = M0 + (M1 - M0) * tau
    return {"z": dae.z, "p": ca.vertcat(*rest, M0, M1, tk, hk),
            "ode": ca.substitute(ode, M, ramp), "alg": ca.substitute(alg, M, ramp)}


def _held(output: str, offset: bool):
    """The torque as an algebraic unknown that holds ``output`` at the margin (``offset``)
    or at zero."""
    def spec(dae, F, tau, tk, hk, sub, ode, alg) -> dict:
        M = dae.p[F.i_M]
        rest = [dae.p[i] for i in range(dae.p.numel()) if i != F.i_M]
        margin = ca.SX.sym("margin")
        held = sub(dae.outputs[output]) - (margin if offset else 0)
        return {"z": ca.vertcat(dae.z, M), "p": ca.vertcat(*rest, tk, hk, margin), "ode": ode,
                "alg": ca.vertcat(alg, held)}
    return spec


#: integrator kind (:attr:`ArcKind.integrator <winchocp.ocp.arcs.base.ArcKind.integrator>`)
#: -> how the torque enters the re-simulated DAE
_TORQUES = {"fixed": _given_torque, "linear": _ramp, "taut": _held("taut", True), "speed": _held("a", False)}


def _integrator(case: str, option_key: tuple, kind: str, points: int, tol: float = VERIFY_RTOL):
    """IDAS over one span with ``points`` + 1 equidistant outputs (see :func:`_problem`).

    Error control on x, v and W only (S and M follow from them; near x = l, where S -> 0, an
    absolute tolerance on S would ask for x beyond double precision), with the absolute
    tolerance (m, m/s, J) 100x below the relative one: at ``tol`` on both, the case of
    :func:`_problem` is re-simulated 4.2e-8 m off its true end, with these 9e-9 m.
    """
    grid = [float(s) for s in np.linspace(0.0, 1.0, points + 1)]
    return integrator(f"verify_{case}_{kind}_{points}", IDAS(), lambda: _problem(case, option_key, kind), grid,
                      tol, 1e-2 * tol, key=option_key, max_num_steps=VERIFY_STEPS)


@memoized("verification outputs", 64)
def _explicit(case: str, option_key: tuple):
    """(t, x, p) -> [taut; S; guard; d guard/dx (2); a] with S eliminated."""
    F = dae_functions(case, option_key)
    dae = F.dae
    sub = lambda e: ca.substitute(e, dae.S, dae.S_explicit)  # noqa: E731
    guard = dae.mode_guard if dae.mode_guard is not None else ca.SX(0)
    guard = sub(guard)
    out = ca.vertcat(sub(dae.outputs["taut"]), dae.S_explicit, guard, ca.jacobian(guard, dae.x).T,
                     sub(dae.ode[1]))
    return ca.Function("explicit", [dae.t, dae.x, dae.p], [out])


def verify(pr, sol: Solution, substeps: int = VERIFY_SUBSTEPS) -> dict:
    """Re-simulate the optimal control with IDAS from the initial state (see module doc).

    Piecewise-constant arcs are integrated interval by interval (a restart at every torque
    step), bang and boundary arcs in one run each.  Where the model changes mode (case 2)
    the end of the arc is moved to where the re-simulated state crosses the mode guard.
    """
    ex = _explicit(pr.case, pr.option_key)
    ex_call = buffered(ex)

    def explicit(t, x, p) -> np.ndarray:
        """The explicit-form outputs at one point, as a flat array."""
        return ex_call(t, x, p)[0].ravel()
    Mb = pr.bound_torque(sol)
    xk = np.array([pr.values["x0"], pr.values["v0"]], float)
    t_now = 0.0
    viol = 0.0
    calls = 0
    used_tol = [VERIFY_RTOL]

    checks: dict[int, list] = {}    # mode -> [(tg, X, M)]: checked at once at the end

    def check(tg, X, M, mode):
        checks.setdefault(mode, []).append((tg, X, M))

    def span(arc, t0, dur, x_start, M_val, pts):
        """Integrate ``dur`` from ``x_start``; torque M_val (fixed kinds) or algebraic."""
        nonlocal calls
        calls += 1
        kind = arc.spec.integrator
        for tol in (VERIFY_RTOL,) + VERIFY_FALLBACK:
            try:
                out = _span(arc, t0, dur, x_start, M_val, pts, kind, tol)
            except RuntimeError:
                if tol == VERIFY_FALLBACK[-1]:
                    raise
                continue  # the next, looser tolerance
            used_tol[0] = max(used_tol[0], tol)
            return out

    def _span(arc, t0, dur, x_start, M_val, pts, kind, tol):
        """One IDAS run of integrator ``kind`` (the arc kind's inputs and torque)."""
        I = buffered(_integrator(pr.case, pr.option_key, kind, pts, tol))  # outputs: xf, zf, ...
        z0, p = arc.spec.replay_inputs(pr, explicit, arc.mode, t0, dur, x_start, M_val)
        x_w = np.append(x_start, 0.0)  # and the work W from 0 (see _problem)
        res = IDAS().call(I, x_w, z0, p)
        return t0 + dur * np.linspace(0.0, 1.0, pts + 1), res[0][:2], arc.spec.replay_torque(M_val, res, pts)

    try:
        with captured_stderr():    # SUNDIALS' messages (of spans retried at a looser tolerance)
            xk, t_now = _replay(pr, sol, span, explicit, check, xk, t_now, Mb, substeps)
    except RuntimeError as err:    # reported as data: the optimum stands, unconfirmed
        reason = " ".join(str(err).split())
        reached = max((float(part[-1][0][-1]) for part in checks.values()), default=0.0)
        return dict(x_error=math.nan, v_error=math.nan, max_path_violation=math.nan, T=reached,
                    integrator_calls=calls, rtol=used_tol[0],
                    failure=f"the IDAS re-simulation failed after t = {reached:.6g} s: {reason}")
    for mode, parts in checks.items():   # S/ms, |M| and |v| on the re-simulation grid
        tg, X, M = (np.concatenate(z, axis=-1) for z in zip(*parts))
        E = np.asarray(ex.map(tg.size)(tg[None, :], X, pr.p_columns(M, mode)))
        v = [pr.margin - E[0].min(), np.max(np.abs(M)) - pr.Mmax]
        if pr.v_max is not None:
            v.append(np.max(np.abs(X[1])) - pr.v_max)
        viol = max(viol, *v)
    return dict(x_error=float(abs(xk[0] - pr.target)), v_error=float(abs(xk[1])),
                max_path_violation=float(max(viol, 0.0)), T=float(t_now), integrator_calls=calls,
                rtol=used_tol[0])


def _replay(pr, sol: Solution, span, explicit, check, xk, t_now: float, Mb: float, substeps: int):
    """Integrate the arcs of ``sol`` one after the other (see :func:`verify`); returns the
    final state and time."""
    for ia, a in enumerate(sol.arcs):
        arc = a.arc
        nxt = sol.arcs[ia + 1].arc if ia + 1 < len(sol.arcs) else None
        mode_change = nxt is not None and nxt.mode != arc.mode
        pieces = arc.spec.replay_pieces(a, Mb, substeps)
        for j, (dur, M_val, pts) in enumerate(pieces):
            x_start = xk.copy()
            tg, X, M = span(arc, t_now, dur, x_start, M_val, pts)
            if j == len(pieces) - 1 and mode_change:
                # the model switches mode where the guard vanishes: move the arc end there
                for _ in range(8):
                    E = explicit(tg[-1], X[:, -1], pr.p_columns(M[-1], arc.mode)[:, 0])
                    gval, gdot = E[2], E[3] * X[1, -1] + E[4] * E[5]
                    if abs(gval) < 1e-13 * max(1.0, pr.values["l"]) or gdot == 0.0:
                        break
                    dur = dur - gval / gdot
                    tg, X, M = span(arc, t_now, dur, x_start, M_val, pts)
            check(tg, X, M, arc.mode)
            xk = X[:, -1]
            t_now = float(tg[-1])
    return xk, t_now
