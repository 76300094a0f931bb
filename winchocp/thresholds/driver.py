"""Threshold torque: the smallest constant M that winds the whole rope from rest, and dM*/dp.

``threshold(case, params, options)`` solves a regular characterisation ``G(M) = 0`` by Newton
with forward sensitivities (``physics.md``, "Thresholds and their sensitivities").  Everything
is derived from the case's DAE (``Model.dae``): the acceleration ``a(t, x, v; p)`` with the
tension S eliminated (``DAE.ode_explicit``), nothing is re-derived by hand.  Sensitivities
come from the variational equations dY/dtheta' = f_y Y + f_theta, built symbolically from the
same expressions and integrated together with the state by CVODES in one call (so one
"integrator call" is one CVODES run, nominal and sensitivities together).

Characterisations (units: M in N m, x in m, t in s, v in m/s, w in m^2/s^2):

* ``static`` (case 1, 2; case 3 with thin rope): ``G(M) = a(x0, v=0; M)``, the torque that
  balances the gravity torque ms(x0) g r(x0) at the start (eq. 3.6, 3.10), chosen when
  w(x; M*) = v^2 stays positive on (x0, l].
* ``x-domain`` (autonomous cases, eq. 3.24/3.25): with x as independent variable, w = v^2
  obeys ``dw/dx = 2 a(x, v)`` and, because a = A(x) + B(x) v^2 (checked), the linear ODE
  ``dw/dx = 2 (A + B w)``.  ``G(M) = min_x w(x; M)``; at the root w = dw/dx = 0 at x*, an
  unstable equilibrium that the threshold trajectory approaches as t -> infinity.  w is affine
  in M, so Mc(x) = M - w(x; M)/w_M(x) is the torque that makes w(x) vanish and M* = max_x Mc:
  a survey on a grid seeds Newton on [w(x*), dw/dx(x*)] = 0 with M eliminated (safeguarded
  by a bracket on x*); a second survey at M* confirms that x* is the global minimum.
* ``time-domain`` (case 4, eq. 3.33, explicit in t): ``G(M) = v(T; M)`` at a late time T.
  In case 4 no finite-time tangency exists: wherever v = a = 0, v'' = da/dt = -M alpha / (r^2
  (Mb + m)) < 0, so min_t v(t; M) only tends to 0 as M -> M*+ (with t_min -> infinity).  The
  threshold trajectory follows the moving equilibrium ms g r(t) = M to x -> l; the roots M_T
  converge like exp(-lambda T) (lambda: growth rate of the unstable mode) and T is raised
  until the extrapolated change is below ``htol`` M* (Newton safeguarded by a sign bracket).

dM*/dp = -(dG/dp)/(dG/dM) at the root (envelope theorem: dG/dx* = 0).
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from .. import checks
from ..errors import InfeasibleError, IntegrationError, ParameterError, unknown_name
from ..models import get_model
from ..results.threshold import ThresholdResult
from .kernel import GRID, kernel
from .solve import _Solve

REL = 1e-6  #: relative torque offset of the two verification simulations


def threshold_inputs(model, params: Mapping[str, Any] | None = None,
                     options: Mapping[str, Any] | None = None) -> tuple[dict, dict]:
    """The checked (values, options) of a threshold computation: every name but ``M`` (the
    unknown), from rest, with rope left to wind; a name in both mappings must agree."""
    params = checks.mapping("params", params, "{'gr': 0.02}")
    options = checks.mapping("options", options, "{'bending': False}")
    for name in options:  # a physical value given as an option was used silently (an audit)
        if name not in model.option_map:
            raise unknown_name(f"option of case {model.name}", name, model.option_map)
    for name in set(params) & set(options):
        if params[name] != options[name]:
            raise ParameterError(name, f"given as {params[name]!r} in params and {options[name]!r} "
                                 "in options", "one value")
    merged = {**params, **options}
    if "M" in merged:
        raise ParameterError("M", "is the unknown of the threshold computation and cannot be set",
                             "any parameter of the case except M")
    values, opts = model.resolve(merged, hidden=("M",))
    if values["v0"] != 0.0:
        raise ParameterError("v0", f"{values['v0']!r}: the threshold is defined from rest", "0")
    if values["x0"] >= values["l"]:
        raise ParameterError("x0", f"{values['x0']!r}: the rope is already wound", f"0 <= x0 < l = {values['l']:g}")
    return values, opts


def threshold(case, params: Mapping[str, Any] | None = None, options: Mapping[str, Any] | None = None,
              *, rtol: float = 1e-11, atol: float = 1e-13, verify: bool = True,
              max_torque: float | None = None, htol: float = 1e-12, grid: int = GRID,
              start: ThresholdResult | None = None) -> ThresholdResult:
    """The threshold torque M* (N m) of ``case`` and dM*/dp for every physical parameter.

    ``params`` and ``options`` map names to values (options may also be given in ``params``);
    missing ones take the paper's defaults.  ``M`` is the unknown and cannot be set; the start
    is from rest (``v0 = 0``) at ``x0`` (default 0).  ``rtol`` (relative) and ``atol``
    (absolute, on the integrated states: x in m and v in m/s in the time domain, w = v^2 in
    m^2/s^2 in the x-domain) are the CVODES tolerances; ``htol`` the relative horizon error allowed in the time domain.  The search
    range is [ms(x0) g r(x0), ``max_torque``] (default 100 times the static maximum of the
    gravity torque; in the time domain, of the gravity torque at x0 after the first Newton
    horizon if that is larger).  ``verify`` simulates at M*(1 -+ 1e-6) (:func:`winchocp.simulate`).
    ``grid``: output points of the survey runs that seed Newton (at least 50).
    ``start``, a previous result of the same case (one of another case is refused),
    warm-starts Newton (continuation).  ``options`` holds option names only.

    Raises :class:`ParameterError` for bad input and :class:`InfeasibleError` when no
    threshold is in reach (beyond the search range, or the rope goes slack first).
    """
    started = time.perf_counter()
    model = get_model(case)
    values, opts = threshold_inputs(model, params, options)
    rtol = checks.number("rtol", rtol, 1e-15, 1e-3, high_open=True)
    atol = checks.number("atol", atol, 0.0, 1e-3, low_open=True, high_open=True)  # CVODES refuses 0
    htol = checks.number("htol", htol, 1e-15, 1e-3, high_open=True)
    # the survey finds the minimum of the speed along the run; a handful of points misses it
    grid = checks.integer("grid", grid, 50, allowed="an integer >= 50 (default 401)")
    verify = checks.flag("verify", verify)
    if max_torque is not None:
        max_torque = checks.number("max_torque", max_torque, 0.0, math.inf, low_open=True, high_open=True,
                                   allowed="a finite number > 0 (N m)")
    K = kernel(model, opts, float(rtol), float(atol), int(grid))
    job = _Solve(K, values, math.inf, float(htol))
    tmax = job.static_max()
    job.max_torque = float(max_torque) if max_torque is not None else 100.0 * job.torque_scale(tmax)
    if start is not None and not isinstance(start, ThresholdResult):
        raise ParameterError("start", f"{type(start).__name__} is not a ThresholdResult", "a ThresholdResult")
    if start is not None and start.case != model.name:
        raise ParameterError("start", f"a result of case {start.case}, not of {model.name}",
                             f"a ThresholdResult of case {model.name}")
    solve = job.solve_x if K.kind == "x" else job.solve_t
    try:
        out = solve(start)
    except IntegrationError:
        if start is None:
            raise
        # a continuation guess too far off (a coarse sweep of case 4's alpha: M = 8597 for a
        # threshold of 1554 ran the integration out of its domain): from the start, cold
        out = solve(None)
    if out["M"] > job.max_torque:
        raise InfeasibleError("M", f"the threshold {out['M']:.6g} N m exceeds the search range "
                              f"(max_torque = {job.max_torque:g} N m)")
    job.slack_check(out)
    elapsed = time.perf_counter() - started
    Ms = job.static(job.parts[0][2])[0]
    M = float(out["M"])
    sens = {n: float(out["sens"][i]) + 0.0 for i, n in enumerate(K.names) if n != "M"}  # + 0.0: no -0
    dx = {n: float(out["dx"][i]) for i, n in enumerate(K.names) if n != "M"} if "dx" in out else {}
    texts = {
        "static": "G(M) = a(x0, v=0; M) = 0: M* balances the gravity torque ms(x0) g r(x0) at the start; "
                  "w = v^2 stays positive on (x0, l] for M > M*",
        "x-domain": "G(M) = min over x of w(x; M), w = v^2 with x as independent variable "
                    "(dw/dx = 2 a); at x* w = dw/dx = 0, an equilibrium reached as t -> infinity",
        "time-domain": f"G(M) = v(T; M) at T = {out.get('T', 0):.4g} s: v -> 0 only as t -> infinity "
                       "along the moving equilibrium ms g r(t) = M (no finite-time tangency)",
    }
    verified, status, message = {"below": None, "above": None}, "unverified", ""
    if verify:
        verified, notes = _verify(model, values, opts, M, _passage_time(out))
        ok = verified["above"] == "fully_wound" and verified["below"] != "fully_wound"
        status = "verified" if ok else "verification_failed"
        message = f"simulations at M*(1 -+ {REL:g}): {notes}"
    physical = {k: v for k, v in values.items() if k != "M"}
    return ThresholdResult(
        case=model.name, params=physical, options=dict(opts), threshold=M, sensitivities=sens,
        method=out["method"], characterisation=texts[out["method"]], iterations=job.iterations,
        integrations=job.calls, touching={"t": out["t"], "x": float(out["x"])}, verified=verified,
        status=status, message=message, static_torque=float(Ms), static_max=float(tmax),
        residual=float(out["residual"]), error_estimate=float(out["err"]), touching_sensitivities=dx,
        history=np.array(job.history), horizon=out.get("T"), elapsed=elapsed, rtol=float(rtol),
        atol=float(atol))


def sweep(case, param: str, values, params: Mapping[str, Any] | None = None, *,
          progress: Callable | None = None, max_torque: float | None = None) -> list[dict]:
    """Thresholds along ``values`` of the physical parameter ``param`` (continuation: each
    solve starts from the last); one row (a dict) per value: the value, ``threshold``,
    ``static_max``, ``static_torque``, ``method``, ``touching_x``, ``iterations``,
    ``integrations``, ``error`` and ``dM/dp`` for every parameter p.  ``params``: the other
    parameters and options.  ``progress(i, n, row)`` is called after each value.
    ``max_torque`` (N m): the upper end of every solve's search range, as in
    :func:`threshold` (default: per value, as there).

    A value without a threshold in reach gives a row with ``threshold`` NaN and the reason
    in ``error``; the next solve then starts cold.  Bad input (for any of the values) raises
    before the first solve.
    """
    model = get_model(case)
    params = checks.mapping("params", params, "{'gr': 0.02}")
    if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, Iterable):
        raise ParameterError("values", f"{type(values).__name__} is not a sequence of values",
                             "a list or array of numbers")
    values = list(values)  # read once (it may be a generator)
    if progress is not None and not callable(progress):
        raise ParameterError("progress", f"{type(progress).__name__} is not callable", "progress(i, n, row)")
    sweepable = [n for n in model.parameter_map if n not in ("M", "v0")]
    if param in model.option_map:
        raise ParameterError("param", f"{param!r} is an option, not a numeric parameter", ", ".join(sweepable))
    if param in ("M", "v0"):
        why = "the unknown of the threshold" if param == "M" else "the threshold starts from rest"
        raise ParameterError("param", f"{param} cannot be swept ({why})", ", ".join(sweepable))
    if param not in model.parameter_map:
        raise unknown_name(f"sweep parameter of case {model.name}", param, sweepable)
    if param in params:
        raise ParameterError("params", f"{param} is the swept parameter; it cannot also be set",
                             f"{param} only as the swept values")
    for v in values:  # all bad input is reported before the first solve
        threshold_inputs(model, {**params, param: v})
    rows, last = [], None
    for i, v in enumerate(values):
        row = {param: float(v)}
        try:
            res = threshold(model, {**params, param: v}, verify=False, start=last, max_torque=max_torque)
            last = res
            row.update(threshold=res.threshold, static_max=res.static_max,
                       static_torque=res.static_torque, method=res.method,
                       touching_x=res.touching["x"], iterations=res.iterations,
                       integrations=res.integrations, error="")
            row.update({f"dM/d{k}": s for k, s in res.sensitivities.items()})
        except (InfeasibleError, IntegrationError) as err:  # a row that says why; the sweep goes on
            last = None
            row.update(threshold=math.nan, error=" ".join(str(err).split()))
        rows.append(row)
        if progress:
            progress(i + 1, len(values), row)
    return rows


def _passage_time(out: dict) -> float:
    """Time (s) to wind the rope at M*(1 + REL), from the x-domain survey: sum dx / sqrt(w);
    in the time domain the Newton horizon T, the time scale on which the runs near M* leave
    the moving equilibrium (case 4 with g = 1e-6: T = 1.3e5 s, where 5 spans x 100 = 1e4 s
    ended both verification runs at t_end; an audit)."""
    if out["method"] == "time-domain":
        return float(out["T"])
    x, w, wM, M = out["check"]
    x, w = np.concatenate([[x[0] - (x[1] - x[0])], x]), np.concatenate([[0.0], w + REL * M * wM])
    mid = 0.5 * (w[1:] + w[:-1])
    return float(np.sum(np.diff(x) / np.sqrt(np.maximum(mid, 1e-300)))) if np.all(mid > 0) else math.nan


def _verify(model, values: dict, options: dict, M: float, t_est: float = math.nan) -> tuple[dict, str]:
    """Statuses of simulations at M*(1 - REL) and M*(1 + REL), and a note on why.

    Each run goes until a terminal event; ``t_end`` (twice the estimated passage time, else
    5 model spans) is extended x10, x100 unless the run below has already stalled (v crossed
    0: it oscillates about a stable equilibrium).
    """
    from ..simulation import simulate

    out, notes = {}, []
    base = 2 * t_est + model.t_end if math.isfinite(t_est) else 5 * model.t_end
    for key, f in (("below", 1 - REL), ("above", 1 + REL)):
        for k in (1, 10, 100):
            traj = simulate(model.name, {**values, **options, "M": M * f}, method="cvodes",
                            t_end=base * k, rtol=1e-10, atol=1e-12, raise_on_failure=False)
            stalls = sum(e.name == "stalled" for e in traj.events)
            if traj.status != "t_end" or (key == "below" and stalls):
                break
        out[key] = traj.status
        note = f"{key}: {traj.status} at t = {traj.t_final:.4g} s, x_max = {np.max(traj.x):.6g} m"
        notes.append(note + (f", stalled {stalls}x" if stalls else ""))
    return out, "; ".join(notes)
