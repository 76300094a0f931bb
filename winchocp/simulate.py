"""Simulation of a case with SUNDIALS: IDAS on the DAE, CVODES on its ODE form.

One integrator per (model, options, method, tolerances, grid size) is built and cached.  It
integrates over the unit interval of a scaled time tau, t = t_start + span * tau, with
``t_start`` and ``span`` appended to the DAE parameters, so the same compiled integrator
serves every stretch of every run.  Runs advance in chunks; after each chunk the event
guards are checked on the output grid and crossings refined (:mod:`winchocp.events`).
Many parameter sets advance in lockstep through mapped integrator calls (:func:`simulate_many`).
"""
from __future__ import annotations

import contextlib
import math
import os
import tempfile
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from .errors import IntegrationError, ParameterError
from .events import crossings, illinois
from .models import DAE, get_model
from .results.trajectory import EventRecord, SolverStats, Trajectory

METHODS = ("idas", "cvodes")
_CACHE: dict[tuple, ca.Function] = {}
_MAP_CACHE: dict[tuple, ca.Function] = {}
_STDERR_SINK = None
_CHUNKS = 8  # stretches per t_end: bounds the work done past a terminal event


# -- integrators ----------------------------------------------------------------------------
def integrator(dae: DAE, method: str, rtol: float, atol: float, n: int) -> ca.Function:
    """Integrator of one stretch [t_start, t_start + span] with ``n`` equally spaced outputs.

    Time is scaled, t = t_start + span * tau with tau in [0, 1].  Inputs x0, z0 (IDAS only),
    p = [dae.p, t_start, span]; outputs xf, zf (IDAS), qf = work of the torque since
    t_start (J, error-controlled quadrature).  Cached.
    """
    key = (id(dae), method, rtol, atol, n)
    if key not in _CACHE:
        t_start, span, tau = ca.SX.sym("t_start"), ca.SX.sym("span"), ca.SX.sym("tau")
        t = t_start + span * tau
        explicit = method == "cvodes"
        base = dae.dict(explicit=explicit)
        power = dae.outputs["power"]
        if explicit:
            power = ca.substitute(power, dae.S, dae.S_explicit)
        spec = {
            "t": tau, "x": dae.x, "p": ca.vertcat(dae.p, t_start, span),
            "ode": span * ca.substitute(base["ode"], dae.t, t),
            "quad": span * ca.substitute(power, dae.t, t),
        }
        if not explicit:
            spec["z"] = dae.z
            spec["alg"] = ca.substitute(base["alg"], dae.t, t)
        opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 50000, "quad_err_con": True,
                "disable_internal_warnings": True}
        grid = np.linspace(0.0, 1.0, n + 1)[1:]
        _CACHE[key] = ca.integrator(f"{dae.model.name}_{method}_{n}", method, spec, 0.0, grid, opts)
    return _CACHE[key]


def _mapped(f: ca.Function, batch: int) -> ca.Function:
    if batch == 1:
        return f
    key = (id(f), batch)
    if key not in _MAP_CACHE:
        _MAP_CACHE[key] = f.map(batch, "thread", 2)
    return _MAP_CACHE[key]


# -- per-run state --------------------------------------------------------------------------
@dataclass
class _Run:
    values: dict
    options: dict
    breaks: np.ndarray  # torque schedule: M = torques[i] on [breaks[i], breaks[i+1])
    torques: np.ndarray
    t_end: float
    t: float
    x: np.ndarray
    z: float
    work: float
    mode: int
    started: bool = False
    target: float = 0.0
    max_span: float = math.inf
    status: str | None = None
    message: str = ""
    ts: list = field(default_factory=list)
    xs: list = field(default_factory=list)
    zs: list = field(default_factory=list)
    ws: list = field(default_factory=list)
    ps: list = field(default_factory=list)
    events: list = field(default_factory=list)
    stats: dict = field(default_factory=lambda: {"integrator_calls": 0, "steps": 0, "rhs_evals": 0, "jac_evals": 0})

    def segment(self) -> int:
        return int(np.searchsorted(self.breaks, self.t, side="right") - 1)

    def p(self, model) -> list[float]:
        vals = dict(self.values)
        vals["M"] = float(self.torques[min(self.segment(), len(self.torques) - 1)])
        return model.p_vector(vals, self.mode)

    def span(self, chunk: float) -> float:
        """Length of the next stretch: a chunk, cut at the next torque break or t_end."""
        seg = self.segment()
        nxt = self.breaks[seg + 1] if seg + 1 < len(self.breaks) - 1 else self.t_end
        end = min(self.t + min(chunk, self.max_span), nxt, self.t_end)
        if end - self.t < 1e-12 * max(1.0, abs(end)):  # land on a break exactly
            self.t = end
            return self.span(chunk)
        self.target = end
        return end - self.t

    def append(self, t, x, z, w, p):
        self.ts.append(np.atleast_1d(t))
        self.xs.append(np.reshape(x, (2, -1)))
        self.zs.append(np.atleast_1d(z))
        self.ws.append(np.atleast_1d(w))
        self.ps.append(np.repeat(np.reshape(p, (-1, 1)), np.size(t), axis=1))


def _check_setting(name: str, value: float, low: float, high: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, f"{value!r} is not a number", f"{low:g} < {name} < {high:g}") from None
    if not (math.isfinite(value) and low < value < high):
        raise ParameterError(name, f"{value!r} is out of range", f"{low:g} < {name} < {high:g}")
    return value


def _initial_mode(model, dae: DAE, values: dict, x0: np.ndarray) -> int:
    """Mode from the sign of the mode guard; on the boundary, from the starting motion."""
    if dae.guard_function is None:
        return 0
    t0 = 0.0
    guard = float(dae.guard_function(t0, x0, 0.0, model.p_vector(values, 0)))
    if guard != 0.0:
        return int(guard > 0)
    if x0[1] != 0.0:
        return int(x0[1] > 0)
    a_upper = float(dae.acceleration_function(t0, x0, 0.0, model.p_vector(values, 1)))
    return int(a_upper > 0)


# -- public API -----------------------------------------------------------------------------
def simulate(case, params: Mapping[str, Any] | None = None, *, method: str = "idas",
             t_end: float | None = None, rtol: float = 1e-10, atol: float = 1e-12,
             torque: tuple[Sequence[float], Sequence[float]] | None = None,
             n_points: int = 400, raise_on_failure: bool = True) -> Trajectory:
    """Simulate one case from its initial state until a terminal event or ``t_end``.

    ``params`` maps parameter and option names (see ``winchocp cases``) to values; missing
    ones take the paper's defaults.  ``torque=(t_breaks, values)`` replaces the constant
    torque ``M`` by a piecewise-constant one (``values[i]`` on ``[t_breaks[i], t_breaks[i+1])``;
    ``t_end`` then defaults to ``t_breaks[-1]``).  ``n_points`` sets the output grid density
    (points per ``t_end``).  An integrator failure raises :class:`IntegrationError` carrying
    the partial :class:`Trajectory` (``raise_on_failure=False`` returns it, status ``failed``).
    """
    traj = simulate_many(case, [params or {}], method=method, t_end=t_end, rtol=rtol, atol=atol,
                         torque=torque, n_points=n_points)[0]
    if traj.status == "failed" and raise_on_failure:
        raise IntegrationError(traj.message, traj.t_final, traj)
    return traj


def simulate_many(case, param_sets: Sequence[Mapping[str, Any]], *, method: str = "idas",
                  t_end: float | None = None, rtol: float = 1e-10, atol: float = 1e-12,
                  torque: tuple[Sequence[float], Sequence[float]] | None = None,
                  n_points: int = 400) -> list[Trajectory]:
    """Simulate many parameter sets of one case at once; failures are returned as data.

    Runs sharing an option set advance in lockstep through one mapped integrator call per
    chunk (evaluated on two threads).  Returns one :class:`Trajectory` per entry, in order.
    """
    model = get_model(case)
    if method not in METHODS:
        raise ParameterError("method", f"{method!r} is not a known integrator", " or ".join(METHODS))
    rtol = _check_setting("rtol", rtol, 0.0, 1.0)
    atol = _check_setting("atol", atol, 0.0, 1.0)
    if torque is not None:
        breaks = np.asarray(torque[0], dtype=float)
        torques = np.asarray(torque[1], dtype=float)
        if breaks.ndim != 1 or breaks.size < 2 or torques.shape != (breaks.size - 1,) \
                or np.any(np.diff(breaks) <= 0) or not np.all(np.isfinite(torques)) or breaks[0] != 0:
            raise ParameterError("torque", "expected (t_breaks, values) with increasing t_breaks from 0 "
                                 "and one finite value per interval", "len(values) == len(t_breaks) - 1")
    t_end = float(breaks[-1]) if (t_end is None and torque is not None) else \
        (model.t_end if t_end is None else t_end)
    t_end = _check_setting("t_end", t_end, 0.0, math.inf)
    if not isinstance(n_points, (int, np.integer)) or n_points < 2:
        raise ParameterError("n_points", f"{n_points!r} is not an integer >= 2", "an integer >= 2")

    groups: dict[tuple, list[int]] = {}
    runs: list[_Run] = []
    for i, params in enumerate(param_sets):
        values, options = model.resolve(params)
        dae = model.dae(options)
        x0 = np.array([values["x0"], values["v0"]])
        b = breaks if torque is not None else np.array([0.0, t_end])
        tq = torques if torque is not None else np.array([values["M"]])
        run = _Run(values, options, b, tq, t_end, 0.0, x0, 0.0, 0.0, 0)
        run.mode = _initial_mode(model, dae, values, x0)
        run.z = float(dae.tension_function(0.0, x0, 0.0, run.p(model)))
        run.append(0.0, x0, run.z, 0.0, run.p(model))
        runs.append(run)
        groups.setdefault(model.option_key(options), []).append(i)
    for key, idx in groups.items():
        _advance(model, model.dae(dict(key)), [runs[i] for i in idx], method, rtol, atol, n_points)
    return [_assemble(model, model.dae(r.options), r, method, rtol, atol) for r in runs]


# -- the engine -----------------------------------------------------------------------------
def _call(f: ca.Function, runs: list[_Run], x0, z0, p, dae: DAE, method: str):
    """One (mapped) integrator call; returns (X (B,2,n), Z (B,n), Q (B,n), failed mask)."""
    batch = len(runs)
    n = f.size2_out("xf")
    args = {"x0": x0, "p": p}
    if method == "idas":
        args["z0"] = z0
    failed = np.zeros(batch, dtype=bool)
    reasons: list = [None] * batch
    try:
        out = _evaluate(f, batch, args, method)
        X, Q = np.asarray(out["xf"]), np.asarray(out["qf"])
        Z = np.asarray(out["zf"]) if method == "idas" else None
        if batch == 1:
            st = f.stats()
            runs[0].stats["steps"] += int(st.get("nsteps", 0))
            runs[0].stats["rhs_evals"] += int(st.get("nfevals", 0))
            runs[0].stats["jac_evals"] += int(st.get("nlinsetups", 0))
    except RuntimeError:
        if batch == 1:
            raise
        X, Z, Q = np.zeros((2, n * batch)), np.zeros((1, n * batch)), np.zeros((1, n * batch))
        for k in range(batch):  # find which runs failed
            sl = slice(k * n, (k + 1) * n)
            try:
                one = _call(f, runs[k:k + 1], x0[:, k], z0[:, k], p[:, k], dae, method)
                X[:, sl], Q[:, sl] = one[0][0], one[2][0]
                if Z is not None:
                    Z[:, sl] = one[1][0]
            except RuntimeError as err:
                failed[k], reasons[k] = True, err
    for r in runs:
        r.stats["integrator_calls"] += 1
    X = X.reshape(2, batch, n).transpose(1, 0, 2)
    Q = Q.reshape(batch, n)
    if Z is None:  # CVODES: tension from the eliminated algebraic equation
        tf = _mapped(dae.tension_function, batch * n)
        tgrid = (p[-2][:, None] + p[-1][:, None] * np.linspace(0, 1, n + 1)[1:]).ravel()
        Z = np.asarray(tf(tgrid, X.transpose(1, 0, 2).reshape(2, -1), 0,
                          np.repeat(p[:-2], n, axis=1))).reshape(batch, n)
    else:
        Z = Z.reshape(batch, n)
    return X, Z, Q, (failed, reasons)


def _evaluate(f: ca.Function, batch: int, args: dict, method: str) -> dict:
    """Call the (mapped) integrator.  IDAS gets the exact consistent S; IDACalcIC then only
    computes the state derivatives, but its line search is known to fail now and then when
    the S it is handed is already consistent.  On that failure the call is repeated with S
    offset, which IDACalcIC corrects in one Newton step (the equation is linear in S).
    """
    try:
        with _captured_stderr():
            return _mapped(f, batch)(**args)
    except RuntimeError as err:
        if method != "idas" or "IDACalcIC" not in str(err):
            raise
        z0 = np.asarray(args["z0"], dtype=float)
        with _captured_stderr():
            return _mapped(f, batch)(**{**args, "z0": z0 + 1.0 + np.abs(z0)})


@contextlib.contextmanager
def _captured_stderr():
    """Keep SUNDIALS' C-level messages off the terminal; on failure, add them to the error."""
    global _STDERR_SINK
    if _STDERR_SINK is None:
        _STDERR_SINK = tempfile.TemporaryFile()
    sink = _STDERR_SINK
    sink.seek(0)
    sink.truncate()
    saved = os.dup(2)
    os.dup2(sink.fileno(), 2)
    try:
        yield
    except RuntimeError as err:
        os.dup2(saved, 2)
        sink.seek(0)
        text = sink.read().decode(errors="replace").strip()
        if text:
            raise RuntimeError(f"{err}\nSUNDIALS: {text}") from None
        raise
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _consistent(dae: DAE, t, X, P) -> np.ndarray:
    """Consistent tension S (1, B) for states X (2, B): the algebraic equation solved exactly."""
    t = np.atleast_1d(t)
    return np.asarray(_mapped(dae.tension_function, t.size)(t, X, 0, P)).reshape(1, -1)


def _guards(dae: DAE, t, X, Z, P) -> np.ndarray:
    f = _mapped(dae.event_function, t.size)
    return np.asarray(f(t, X, Z, P)).reshape(len(dae.events), -1)


def _advance(model, dae: DAE, runs: list[_Run], method, rtol, atol, n_points):
    t_end = runs[0].t_end
    chunk = t_end / _CHUNKS
    n = max(4, int(math.ceil(n_points / _CHUNKS)))
    f_grid = integrator(dae, method, rtol, atol, n)
    f_step = integrator(dae, method, rtol, atol, 1)
    tau = np.linspace(0.0, 1.0, n + 1)[1:]
    directions = np.array([e.direction for e in dae.events], dtype=float)
    terminal = np.array([e.action == "terminal" for e in dae.events])
    while True:
        act = [r for r in runs if r.status is None]
        if not act:
            return
        spans = np.array([r.span(chunk) for r in act])
        P = np.column_stack([r.p(model) + [r.t, s] for r, s in zip(act, spans)])
        x0 = np.column_stack([r.x for r in act])
        z0 = _consistent(dae, np.array([r.t for r in act]), x0, P[:-2])
        try:
            X, Z, Q, (failed, failed_reason) = _call(f_grid, act, x0, z0, P, dae, method)
        except RuntimeError as err:  # a single run failed: retry a shorter stretch
            _failed_stretch(act[0], spans[0], method, err)
            continue
        # guards at chunk start + grid for all runs in one mapped call
        T = np.array([r.t for r in act])[:, None] + spans[:, None] * np.concatenate([[0.0], tau])
        XX = np.concatenate([x0.T[:, :, None], X], axis=2)
        ZZ = np.concatenate([z0.T, Z], axis=1)
        PP = np.repeat(P[:-2], n + 1, axis=1)
        G = _guards(dae, T.ravel(), XX.transpose(1, 0, 2).reshape(2, -1), ZZ.ravel(), PP)
        G = G.reshape(len(dae.events), len(act), n + 1)
        requests = []  # (run index, event index, grid column j)
        for i, r in enumerate(act):
            if failed[i]:
                _failed_stretch(r, spans[i], method, failed_reason[i])
                continue
            inclusive = terminal & (not r.started)
            hits = crossings(G[:, i, :], directions, inclusive)
            for j, e in hits:
                requests.append((i, e, j))
                if dae.events[e].action != "continue":
                    break
        located = _refine(model, dae, act, requests, T, XX, ZZ, P, G, directions, f_step, method)
        for i, r in enumerate(act):
            if failed[i]:
                continue
            r.started = True
            r.max_span = min(math.inf, r.max_span * 4)
            mine = [(j, e, loc) for (k, e, j), loc in zip(requests, located) if k == i]
            stop = next(((j, e, loc) for j, e, loc in mine if dae.events[e].action != "continue"), None)
            p_i = P[:-2, i]
            for j, e, (te, xe, ze, we) in mine:
                r.events.append(EventRecord(dae.events[e].name, te, float(xe[0]), float(xe[1])))
            if stop is None:
                r.append(T[i, 1:], X[i], Z[i], r.work + Q[i], p_i)
                r.t, r.x, r.z, r.work = r.target, X[i][:, -1].copy(), float(Z[i, -1]), r.work + Q[i, -1]
                if r.t >= r.t_end:
                    r.status, r.message = "t_end", f"reached t_end = {r.t_end:g} s"
                continue
            j, e, (te, xe, ze, we) = stop
            keep = T[i, 1:j + 1] < te
            r.append(T[i, 1:j + 1][keep], X[i][:, :j][:, keep], Z[i, :j][keep],
                     r.work + Q[i, :j][keep], p_i)
            w_event = (r.work + Q[i, j - 1] if j > 0 else r.work) + we
            r.append(te, xe, ze, w_event, p_i)
            r.t, r.x, r.z, r.work = te, xe.copy(), ze, w_event
            spec = dae.events[e]
            if spec.action == "terminal":
                r.status, r.message = spec.name, f"{spec.description} at t = {te:.10g} s"
            else:
                r.mode = spec.to_mode
                r.z = float(dae.tension_function(te, r.x, 0.0, r.p(model)))


def _refine(model, dae, act, requests, T, XX, ZZ, P, G, directions, f_step, method):
    """Locate every requested crossing; returns (t, x, z, work since grid point) per request."""
    if not requests:
        return []
    ri = np.array([q[0] for q in requests])
    ei = np.array([q[1] for q in requests])
    ji = np.array([q[2] for q in requests])
    t_lo = T[ri, ji]
    width = T[ri, ji + 1] - t_lo
    x_lo = XX[ri, :, ji].T
    p_lo = P[:-2, ri]
    z_lo = _consistent(dae, t_lo, x_lo, p_lo)[0]
    d = directions[ei]
    h_lo = d * G[ei, ri, ji]
    h_hi = d * G[ei, ri, ji + 1]
    hi_pay = [(XX[r, :, j + 1].copy(), float(ZZ[r, j + 1]), None) for r, j in zip(ri, ji)]

    def evaluate(idx, s):
        pp = np.vstack([p_lo[:, idx], t_lo[idx], s])
        X1, Z1, Q1, _ = _call(f_step, [act[k] for k in ri[idx]], x_lo[:, idx],
                                   z_lo[None, idx], pp, dae, method)
        g = _guards(dae, t_lo[idx] + s, X1[:, :, 0].T, Z1[:, 0], p_lo[:, idx])
        h = d[idx] * g[ei[idx], np.arange(idx.size)]
        return h, [(X1[n, :, 0], float(Z1[n, 0]), float(Q1[n, 0])) for n in range(idx.size)]

    xtol = 1e-13 * np.maximum(1.0, np.abs(t_lo)) + 1e-14
    s, pay, _ = illinois(evaluate, width, h_lo, h_hi, hi_pay, xtol)
    out = []
    for k in range(len(requests)):
        if pay[k] is None:  # root at the grid point itself
            out.append((float(t_lo[k]), x_lo[:, k].copy(), float(z_lo[k]), 0.0))
            continue
        xe, ze, we = pay[k]
        if we is None:  # converged on the grid point after the crossing: integrate once
            _, pay2 = evaluate(np.array([k]), np.array([s[k]]))
            xe, ze, we = pay2[0]
        out.append((float(t_lo[k] + s[k]), np.asarray(xe, float), float(ze), float(we)))
    return out


def _failed_stretch(r: _Run, span: float, method: str, err) -> None:
    """After a failed stretch, retry it shorter; give up once it is hopelessly short."""
    reason = " ".join(str(err).split()) if err else "integrator failure"
    r.max_span = span / 8
    if r.max_span < 1e-9 * max(1.0, r.t_end):
        r.status = "failed"
        r.message = (f"{method.upper()} failed at t = {r.t:.10g} s (x = {r.x[0]:.6g} m, "
                     f"v = {r.x[1]:.6g} m/s): {reason}")


def _assemble(model, dae: DAE, r: _Run, method, rtol, atol) -> Trajectory:
    t = np.concatenate(r.ts)
    X = np.concatenate(r.xs, axis=1)
    Z = np.concatenate(r.zs)
    W = np.concatenate(r.ws)
    P = np.concatenate(r.ps, axis=1)
    # IDAS returns S interpolated between its steps, consistent only to the tolerance
    # (about rtol |S|).  As DAE codes do at output times, S is recomputed from the algebraic
    # equation at the interpolated state; how far IDAS's own value was is kept in the stats.
    interpolated = np.asarray(_mapped(dae.alg_function, t.size)(t, X, Z, P)).ravel()
    Z = np.asarray(_mapped(dae.tension_function, t.size)(t, X, Z, P)).ravel()
    alg = np.asarray(_mapped(dae.alg_function, t.size)(t, X, Z, P)).ravel()
    out = np.asarray(_mapped(dae.output_function, t.size)(t, X, Z, P))
    o = dict(zip(dae.output_names, out.reshape(len(dae.output_names), -1)))
    extra = {k: v for k, v in o.items() if k not in ("omega", "r", "ms", "mb", "a", "S", "taut")}
    extra["work"] = W
    energy_error = None
    if dae.has_energy:
        energy = o["kinetic"] + o["potential"]
        energy_error = float(np.max(np.abs(W - (energy - energy[0]))))
    params = {k: r.values[k] for k in r.values}
    if len(r.torques) > 1:
        params["M"] = None
    status = r.status or "t_end"
    return Trajectory(
        case=model.name, method=method, params=params, options=dict(r.options),
        t=t, x=X[0], v=X[1], S=Z, omega=o["omega"], r=o["r"], ms=o["ms"], mb=o["mb"],
        a=o["a"], taut=o["taut"], mode=P[-1].astype(int), events=tuple(r.events),
        status=status, message=r.message, max_alg_residual=float(np.max(np.abs(alg))),
        energy_balance_error=energy_error,
        stats=SolverStats(**r.stats, interpolated_alg_residual=float(np.max(np.abs(interpolated)))), rtol=rtol, atol=atol,
        extra=extra)
