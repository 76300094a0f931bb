"""SUNDIALS integrators built from a model's DAE, cached and called in batches.

One integrator per (DAE, method, tolerances, grid size) is built once (by
:func:`winchocp.numerics.integrator`).  It integrates one stretch [t_start, t_start + span]
in the scaled time tau in [0, 1], t = t_start + span tau, with ``t_start`` and ``span``
appended to the DAE parameters: the same integrator serves every stretch of every run.
IDAS integrates the DAE with S algebraic; CVODES the ODE form with S eliminated
(:mod:`winchocp.numerics.methods`).  Both carry the work of the torque, W = integral of
M omega dt, as a third differential state (W' = M omega, error-controlled): one right-hand
side for all three, where a SUNDIALS quadrature costs a second callback per step
(measured: IDAS 1.36 ms against 0.90 ms for case 1, and W to 2e-12 J instead of 7e-9 J).

Integrators are called through CasADi's buffer API (:func:`winchocp.numerics.buffered`).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .. import numerics
from ..caching import BoundedCache
from ..models import DAE
from ..numerics import Method, buffered, evaluate, forget, get_method

#: the cache of built integrators (that of :func:`winchocp.numerics.integrator`)
_CACHE = numerics.integrator.cache
# batch sizes vary run to run: the newest mapped integrators only
_MAP_CACHE = BoundedCache("mapped integrators", 32, on_evict=lambda entry: forget(entry[1]))
#: ``|S|`` (N) beyond which IDAS is not called: squares of such values overflow, and IDACalcIC
#: does not return on such input (case 1 with g ~ 1e150)
_OVERFLOW = 1e100
#: the largest speed (m/s) the stretch equations see: far above any hoist's (a rope at
#: 10 km/s), a bound only for the continuation past a terminal event
V_MAX = 1e4
#: the length, as a fraction of the rope's, over which the continuation past a bound coasts
CONTINUATION = 0.05


def integrator(dae: DAE, method: str | Method, rtol: float, atol: float, n: int) -> ca.Function:
    """Integrator of one stretch with ``n`` equally spaced outputs (tau = 1/n, ..., 1).

    Inputs ``x0 = [x, v, W]``, ``z0`` (IDAS only), ``p = [dae.p, t_start, span]``; outputs
    ``xf`` (x, v and the work of the torque W, J) and ``zf`` (IDAS).
    """
    method = get_method(method)
    return numerics.integrator(f"{dae.model.name}_{method.name}_{n}", method, lambda: stretch_spec(dae, method),
                               n, rtol, atol, key=id(dae), owner=dae)


def stretch_spec(dae: DAE, method: Method, coast: bool = False) -> dict:
    """The problem dict of one stretch in the scaled time tau, with the work W as a state."""
    t_start, span, tau = ca.SX.sym("t_start"), ca.SX.sym("span"), ca.SX.sym("tau")
    base = method.spec(dae)
    power = dae.outputs["power"]
    if method.explicit:
        power = ca.substitute(power, dae.S, dae.S_explicit)
    # Past a terminal event (x > l or x < 0) the stretch goes on to its end before the
    # event is seen, and the equations turn singular there (negative hanging mass).  The
    # physics is therefore evaluated at x clamped to [0, l] (and |v| <= V_MAX): identical
    # inside the rope's range, a harmless continuation outside it.  Past the bound, the part
    # of the acceleration that depends on v fades out over CONTINUATION * l (where it grows
    # with v^2, case 3 with exact kinematics, the run would otherwise run away), the factor
    # being 1 with zero slope at the bound; with ``coast`` (the stacked engine's equations)
    # all of it fades, so that a run crossing a bound inside a stack adds neither a jump nor
    # a runaway to the stack's equations.
    length = dae.p[dae.p_names.index("l")]
    bounded = ca.fmin(ca.fmax(dae.x[0], 0), length)
    fade = 1 / (1 + ((dae.x[0] - bounded) / (CONTINUATION * length))**2)
    old = ca.vertcat(dae.t, dae.x)
    t = t_start + span * tau
    new = ca.vertcat(t, bounded, ca.fmin(ca.fmax(dae.x[1], -V_MAX), V_MAX))
    acc = ca.substitute(base["ode"][1], old, new)
    rest = 0 if coast else ca.substitute(base["ode"][1], old, ca.vertcat(t, bounded, 0))
    work = ca.SX.sym("W")
    spec = {"t": tau, "x": ca.vertcat(dae.x, work), "p": ca.vertcat(dae.p, t_start, span),
            "ode": span * ca.vertcat(dae.x[1], fade * acc + (1 - fade) * rest, ca.substitute(power, old, new))}
    if method.algebraic:
        spec["z"] = dae.z
        spec["alg"] = ca.substitute(base["alg"], old, new)
    return spec


def mapped(f: ca.Function, batch: int) -> ca.Function:
    """``f`` mapped over ``batch`` columns (cached).  Serial: CasADi's "thread" map was
    measured no faster here (277 against 301 us per run of case 1, 1,000 runs) and far
    slower on a few columns (196 against 59 us for 2 event locations)."""
    if batch == 1:
        return f
    key = (id(f), batch)
    hit = _MAP_CACHE.get(key)
    if hit is None or hit[0] is not f:
        hit = _MAP_CACHE.put(key, (f, f.map(batch, "serial")))
    return hit[1]


def pointwise(f: ca.Function, t, X, P, Z=0.0) -> np.ndarray:
    """Evaluate a (t, x, z, p) function of the DAE on every column (numpy replay of its SX)."""
    t = np.atleast_1d(np.asarray(t, dtype=float)).reshape(1, -1)
    return evaluate(f, t, X, np.atleast_2d(Z), P)


def consistent_tension(dae: DAE, t, X, P) -> np.ndarray:
    """The S (1 x B) solving the algebraic equation exactly at states X (2 x B)."""
    return pointwise(dae.tension_function, t, X, P).reshape(1, -1)


def run_batch(f: ca.Function, dae: DAE, method: Method, x0, p, stats: list | None = None,
              count_steps: bool = True):
    """Integrate B stretches in one mapped call.

    ``x0`` is (2, B), ``p`` (P + 2, B).  Returns ``X`` (B, 2, n), ``Z`` (B, n; the
    integrator's own S; None for CVODES), ``W`` (B, n; the work since the start of the
    stretch) and a list with the exception of every stretch that failed (None where it
    succeeded).  A failure of the mapped call is narrowed down by integrating the stretches
    one by one.  ``stats`` (one dict per stretch) counts the calls and, with
    ``count_steps``, receives SUNDIALS' step and evaluation counters of a single stretch
    (reading them costs ~30 us, a tenth of a short integration).
    """
    batch = x0.shape[1]
    z0 = consistent_tension(dae, p[-2], x0, p[:-2]) if method.algebraic else None
    errors: list = [None] * batch
    try:
        if z0 is not None and not np.all(np.abs(z0) < _OVERFLOW):  # NaN fails the test too
            raise RuntimeError(f"the consistent tension S = {float(np.max(np.abs(z0))):.3g} N at the start of the "
                               "stretch overflows the equations (IDAS does not return on such input)")
        XW, Z = _call(f, batch, np.vstack([x0, np.zeros((1, batch))]), z0, p, method)
        n = XW.shape[1] // batch
        if batch == 1 and stats is not None and count_steps:
            st = buffered(f).stats()
            for key, name in (("steps", "nsteps"), ("rhs_evals", "nfevals"), ("jac_evals", "nlinsetups")):
                stats[0][key] += int(st.get(name, 0))
    except RuntimeError as err:
        n = f.size2_out(0)  # (a SWIG call: ~10 us)
        if batch == 1:
            errors[0] = err
            XW, Z = np.full((3, n), np.nan), np.full((1, n), np.nan)
        else:
            XW, Z = np.zeros((3, n * batch)), np.zeros((1, n * batch))
            for k in range(batch):
                sl = slice(k * n, (k + 1) * n)
                xk, zk, wk, ek = run_batch(f, dae, method, x0[:, k:k + 1], p[:, k:k + 1],
                                           None if stats is None else stats[k:k + 1], count_steps)
                XW[:2, sl], XW[2, sl], errors[k] = xk[0], wk[0], ek[0]
                if zk is not None:
                    Z[:, sl] = zk[0]
    if stats is not None:
        for s in stats:
            s["integrator_calls"] += 1
    X = XW[:2].reshape(2, batch, n).transpose(1, 0, 2)
    W = XW[2].reshape(batch, n)
    Z = Z.reshape(batch, n) if method.algebraic else None  # CVODES has no S
    return X, Z, W, errors


def _call(f: ca.Function, batch: int, x0, z0, p, method: Method):
    """(xf, zf) of the (mapped) integrator (zf None without algebraic states).  IDAS is
    handed the exact consistent S (:meth:`winchocp.numerics.IDAS.call`)."""
    out = method.call(buffered(mapped(f, batch)), x0, z0, p)
    return out[0], (out[1] if method.algebraic else None)
