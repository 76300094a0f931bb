"""The events of a stretch: which crossings of the event guards are located, where they
are, and which are no events (grazes, rests on a bound).

:func:`~winchocp.simulation.driver.simulate_many` integrates a stretch of every active run
in one call (a :class:`Stretch`), finds the sign changes and hidden excursions of the event
guards on its output grid (:func:`~winchocp.simulation.events.crossings`) and locates them
here, all runs in lockstep (:func:`~winchocp.simulation.events.locate`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..models import DAE
from .events import locate
from .integrators import pointwise


@dataclass
class Stretch:
    """One integrated stretch of the active runs ``act`` (B of them) on n output intervals.

    ``spans`` (B,) are the stretch lengths (s), ``P`` (P + 2, B) the integrator parameters
    (the DAE's, then t_start and span), ``X`` (B, 2, n), ``Z`` (B, n; IDAS's own S, else
    None) and ``Q`` (B, n; the work since the start of the stretch) the integrated outputs,
    ``errors`` (B) the failure of each run's stretch or None.  ``T`` (B, n + 1), ``XX``
    (B, 2, n + 1) and ``QQ`` (B, n + 1) add the start as column 0; ``G`` and ``D``
    (events, B, n + 1) are the guards and their time derivatives there.
    """

    act: list
    spans: np.ndarray
    P: np.ndarray
    X: np.ndarray
    Z: np.ndarray | None
    Q: np.ndarray
    errors: list
    T: np.ndarray
    XX: np.ndarray
    QQ: np.ndarray
    G: np.ndarray
    D: np.ndarray


def _guards(dae: DAE, t, X, P):
    """At columns (t, X, P): guards (E, N), their rates (E, N), x' (2, N), x'' (2, N), power (N)."""
    out = pointwise(dae.event_function, t, X, P)
    e = len(dae.events)
    return out[:e], out[e:2 * e], out[2 * e:2 * e + 2], out[2 * e + 2:2 * e + 4], out[-1]


def _stop_column(run_hits: list, events, n: int) -> int:
    """The grid interval of a run's first certain stop: a sign change of a terminal or
    switching event.  Every crossing up to it is located, hidden excursions included (one
    that the integration does not confirm must not hide a later sign change)."""
    return min((j for j, e, s in run_hits if s is None and events[e].action != "continue"), default=n)


def _stops_all_grazed(batch: list, found: list, events) -> dict:
    """Per run of this round: did its located stopping crossings all turn out grazes (False),
    with no failure (None) among its locations?  (One pass over the batch.)"""
    failed, stops = set(), {}
    for (i, e, _j, _s), loc in zip(batch, found):
        if loc is None:
            failed.add(i)
        elif events[e].action != "continue":
            stops.setdefault(i, []).append(loc)
    return {i: i not in failed and not any(locs) for i, locs in stops.items()}


def _drop_grazes(dae: DAE, st: Stretch, requests: list, located: list, rtol: float, atol: float,
                 span: float, directions: np.ndarray) -> None:
    """Position crossings that the integration cannot tell from staying on the bound are
    dropped (marked False, as an unconfirmed hidden excursion):

    - a graze (events with ``grazes``: x reaching 0, ``rope_unwound``): met with the
      acceleration already turning x back, so slowly that x would go past the bound by no
      more than the integration tolerance of x (v^2 / 2|a| <= 10 (atol + rtol l)): which side
      the computed x ends up on is decided by the integration error.  The case: a
      time-reversible oscillation from rest at x0 = 0 (case 3 just above m g r0) returns to
      x = 0 with v = 0 exactly, which CVODES at rtol 1e-10 would otherwise take for
      rope_unwound in 18 of 33 random parameter sets.
    - a rest on the bound (every position event): speed and acceleration so small that x
      would not move past it by that tolerance in the rest of the run (``|v| T + |a| T^2 / 2``,
      T = t_end - t, at least ``span``, the case's default t_end: a crossing in the last
      nanosecond of a run is still one), and the integrated guard ``G`` not past the bound
      by that tolerance at any later point of the stretch (case 4 from rest at x = 0 with
      M = m g r0: v = a = 0 there, but the growing radius pulls the rope off at once).  The
      case: case 4 fully wound at rest with M = 0, where round-off speeds of 1e-16 m/s
      would otherwise end the run with fully_wound at the first grid point (0.05 s with
      IDAS, 0.033 s with CVODES).
    - likewise a speed crossing (``speed`` events: ``stalled``) with an acceleration that
      would not change v by its tolerance in the rest of the run (``|a| T <= 10 atol``), nor
      does the integrated v later in the stretch: the same rope at rest, where IDAS's
      round-off speeds cross 0 and would make a 'stall'."""
    P, act, G = st.P, st.act, st.G
    cand = [q for q, ((i, e, _j, _s), loc) in enumerate(zip(requests, located))
            if loc and (dae.events[e].position or dae.events[e].speed)]
    if not cand:
        return
    t = np.array([located[q][0] for q in cand])
    runs = [requests[q][0] for q in cand]
    xd = np.zeros((2, len(cand)))
    unknown = [n for n, q in enumerate(cand) if located[q][3] is None]  # a crossing at a grid point
    for n, q in enumerate(cand):
        if located[q][3] is not None:
            xd[:, n] = located[q][3]
    if unknown:
        X = np.column_stack([located[cand[n]][1] for n in unknown])
        xd[:, unknown] = _guards(dae, t[unknown], X, P[:-2, [runs[n] for n in unknown]])[2]
    length = P[dae.p_names.index("l"), runs]
    for n, q in enumerate(cand):
        i, e, j, _s = requests[q]
        spec = dae.events[e]
        d, v, a = spec.direction, float(xd[0, n]), float(xd[1, n])  # Python floats overflow to inf quietly
        tol = 10.0 * (atol + rtol * length[n])
        rest = max(act[i].t_end - t[n], span)
        later = directions[e] * G[e, i, j + 1:]  # how far past the bound the stretch goes on
        reach = float(np.max(later)) if later.size else 0.0
        if spec.speed:
            if abs(a) * rest <= 10.0 * atol and reach <= 10.0 * atol:
                located[q] = False
        elif abs(v) * rest + 0.5 * abs(a) * rest * rest <= tol and reach <= tol:
            located[q] = False
        # moving past the guard (not at rest on it: a start at x = 0 from rest that the
        # growing gravity torque pulls down at once is rope_unwound at the start)
        elif spec.grazes and d * v > 0 and d * a < 0 and v * v <= 2.0 * abs(a) * tol:
            located[q] = False


def _restart_side(g: np.ndarray, directions: np.ndarray, just_fired: set) -> None:
    """After a mode switch the state sits on the switching guard, within round-off on either
    side.  Guards that are zero to round-off at the restart are put on their "before" side
    (so that a sibling event of the opposite direction, e.g. ground_touched right after
    ground_cleared, is still seen when it comes); the event just handled is suppressed."""
    if not just_fired:
        return
    for e in range(g.shape[0]):
        ztol = 1e-10 * (1.0 + np.max(np.abs(g[e])))
        if e not in just_fired and abs(g[e, 0]) <= ztol:
            g[e, 0] = -directions[e] * ztol


def _locate(dae: DAE, engine, st: Stretch, requests: list, directions: np.ndarray) -> list:
    """Locate every requested crossing ``(run, event, column before it, hint)`` of the
    stretch: (t, x, work since the grid point, x' there or None), None on failure, False
    for a hidden excursion that the integration does not confirm."""
    if not requests:
        return []
    act, T, XX, QQ, P, G, D = st.act, st.T, st.XX, st.QQ, st.P, st.G, st.D
    ri, ei, ji = (np.array(c) for c in list(zip(*requests))[:3])
    hints = [q[3] for q in requests]
    d = directions[ei]
    t_lo, t_hi = T[ri, ji], T[ri, ji + 1]
    x_lo, x_hi, p_lo = XX[ri, :, ji].T, XX[ri, :, ji + 1].T, P[:-2, ri]
    h_lo, h_hi = d * G[ei, ri, ji], d * G[ei, ri, ji + 1]
    d_lo, d_hi = d * D[ei, ri, ji], d * D[ei, ri, ji + 1]
    hi_payload = [None] * len(ri)  # needed only where the crossing is the grid point itself
    at_hi = np.flatnonzero(h_hi == 0)
    if at_hi.size:
        _, _, xd, xdd, pw = _guards(dae, t_hi[at_hi], x_hi[:, at_hi], p_lo[:, at_hi])
        for n, q in enumerate(at_hi):
            hi_payload[q] = (x_hi[:, q], QQ[ri[q], ji[q] + 1] - QQ[ri[q], ji[q]], xd[:, n], xdd[:, n], pw[n])

    def evaluate(idx, t):
        pp = np.vstack([p_lo[:, idx], t_lo[idx], t - t_lo[idx]])
        X1, _, Q1, errors = engine.integrate(1, x_lo[:, idx], pp, [act[k].stats for k in ri[idx]],
                                             count_steps=False)
        g, dg, xd, xdd, pw = _guards(dae, t, X1[:, :, 0].T, p_lo[:, idx])
        cols = np.arange(idx.size)
        h = d[idx] * g[ei[idx], cols]
        for n, e in enumerate(errors):
            if e is not None:
                h[n] = np.nan
        return h, d[idx] * dg[ei[idx], cols], [(X1[n, :, 0], Q1[n, 0], xd[:, n], xdd[:, n], pw[n])
                                               for n in range(idx.size)]

    # a hidden excursion (no sign change at the grid points) is confirmed by integrating to
    # the peak of its Hermite interpolant, which then closes the bracket
    hidden = np.array([s is not None for s in hints])
    real = np.ones(len(ri), dtype=bool)
    pre_failed = np.zeros(len(ri), dtype=bool)
    if hidden.any():
        idx = np.flatnonzero(hidden)
        t_peak = t_lo[idx] + np.array([hints[q] for q in idx]) * (t_hi[idx] - t_lo[idx])
        hp, dp, pay = evaluate(idx, t_peak)
        for n, q in enumerate(idx):
            if not np.isfinite(hp[n]):
                pre_failed[q] = True
            elif hp[n] >= 0:
                t_hi[q], h_hi[q], d_hi[q], hi_payload[q] = t_peak[n], hp[n], dp[n], pay[n]
            else:
                real[q] = False
    tol = 1e-13 * np.maximum(1.0, np.abs(t_hi)) + 1e-13
    keep = np.flatnonzero(real & ~pre_failed)
    everything = keep.size == len(ri)  # as a rule: no copies
    sub = (lambda a: a) if everything else (lambda a: a[keep])  # noqa: E731
    t_ev, payload, delta, failed = np.zeros(len(ri)), [False] * len(ri), np.zeros(len(ri)), np.zeros(len(ri), bool)
    if keep.size:
        res = locate(evaluate if everything else (lambda idx, t: evaluate(keep[idx], t)), sub(t_lo), sub(t_hi),
                     sub(h_lo), sub(h_hi), sub(d_lo), sub(d_hi), [hi_payload[q] for q in keep], sub(tol))
        t_ev[keep], delta[keep], failed[keep] = res[0], res[2], res[3]
        for n, q in enumerate(keep):
            payload[q] = res[1][n]
    return _crossing_points(t_ev, payload, delta, failed | pre_failed, real, x_lo)


def _crossing_points(t_ev, payload, delta, failed, real, x_lo) -> list:
    """The located crossings as (t, x, work since the grid point, x' there or None): a
    Taylor step of length ``delta`` from the integrated point of ``payload`` (None: the
    crossing is the grid point itself); None where the location failed, False where a
    hidden excursion was not confirmed (``real`` False)."""
    out = []
    for k, pay in enumerate(payload):
        if not real[k]:
            out.append(False)  # a hidden excursion that the integration did not confirm
        elif failed[k]:
            out.append(None)
        elif pay is None:  # the crossing is the grid point itself
            out.append((float(t_ev[k]), x_lo[:, k].copy(), 0.0, None))
        else:  # Taylor step of length delta from the integrated point
            x, w, xd, xdd, pw = pay
            dt = delta[k]
            x_ev = np.asarray(x + xd * dt + 0.5 * xdd * dt * dt, float)
            # non-finite: the equations overflow there (l = 1e-300 gave x = inf, v = NaN)
            out.append((float(t_ev[k]), x_ev, float(w + pw * dt), np.asarray(xd + xdd * dt, float))
                       if np.all(np.isfinite(x_ev)) else None)
    return out


def predicted_stretch(model, dae: DAE, runs: list, directions: np.ndarray) -> Stretch:
    """The stretch of runs that stand at the start of the scout interval in which the
    stacked engine predicted their stop: one interval, from the run's exact state to the
    scout's state at the interval's end (``Run.ahead``).  Its crossings are located by
    exact re-integrations from the start like any other; the end itself is never kept."""
    B = len(runs)
    t0 = np.array([r.t for r in runs])
    t1 = np.array([r.ahead[0] for r in runs])
    spans = t1 - t0
    P = np.column_stack([r.p(model) + [r.t, s] for r, s in zip(runs, spans)])
    X = np.stack([r.ahead[1] for r in runs])[:, :, None]  # (B, 2, 1)
    Q = np.array([[r.ahead[2]] for r in runs])
    x0 = np.stack([r.x for r in runs])
    T = np.column_stack([t0, t1])
    XX = np.concatenate([x0[:, :, None], X], axis=2)
    QQ = np.concatenate([np.zeros((B, 1)), Q], axis=1)
    GD = pointwise(dae.guard_values_function, T.ravel(), XX.transpose(1, 0, 2).reshape(2, -1),
                   np.repeat(P[:-2], 2, axis=1)).reshape(2, len(dae.events), B, 2)
    G, D = GD[0], GD[1]
    for i, r in enumerate(runs):
        if r.just_fired:
            _restart_side(G[:, i], directions, r.just_fired)
    Z = np.full((B, 1), np.nan)  # no tension of the integrator's own at the end (never kept)
    return Stretch(runs, spans, P, X, Z, Q, [None] * B, T, XX, QQ, G, D)
