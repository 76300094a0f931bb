"""Event detection on an output grid and vectorised root location.

CasADi's own integrator events are experimental (IDAS ignores them, CVODES fires in one
direction only: casadi issue #4393), so events are located here.  Guards and their time
derivatives are evaluated on the integrator's output grid; a sign change in the event's
direction brackets a crossing; a cubic Hermite interpolant of the guard gives a first guess
and a safeguarded Newton iteration, re-integrating from the grid point before the crossing,
finishes it (two integrator calls for a typical event).  Many brackets are refined in
lockstep so that one mapped integrator call serves a whole batch of runs.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np


def crossings(guards: np.ndarray, rates: np.ndarray, dt: np.ndarray, directions: np.ndarray,
              inclusive: np.ndarray, suppress: np.ndarray, every: np.ndarray) -> list[list[tuple]]:
    """Where event guards cross zero in their direction, for a batch of stretches.

    ``guards`` and ``rates`` (their time derivatives) are (events, runs, points); column 0
    is the start of each stretch; ``dt`` (runs, points - 1) are the interval lengths.  A
    crossing between columns j and j+1 is seen in two ways:

    - a sign change: the guard strictly on the "before" side at j, on or past zero at j+1;
    - a hidden excursion: before-side at both ends, but the cubic Hermite interpolant of the
      guard (values and rates at both ends) reaches past zero inside the interval.  Its
      fraction ``s`` of the interval is a hint where to look; it is confirmed by integration.

    ``inclusive`` (runs, events): a guard exactly at zero at column 0 counts as "before", and
    one already past zero there is a crossing at column 0 (terminal events at the start of
    a run: x0 = 0 with the rope running off, a rope slack from the start).  ``suppress``
    (runs, events): ignore column 0 (the event has just been handled there).  ``every[e]``:
    report every crossing, not only the first.  Returns, per run, ``(j, e, s)`` sorted by j;
    ``s`` is None for a sign change.
    """
    h = guards * directions[:, None, None]  # before: h < 0, after: h >= 0
    hb, ha = h[..., :-1], h[..., 1:]
    inc, sup = inclusive.T, suppress.T
    before = hb < 0
    # a guard exactly at zero at the start (a run from rest: v = omega = 0) is on the
    # "before" side if it leaves zero that way -- a later crossing is then an event (v rising
    # and falling back within the first interval is a stall) -- and, for terminal events
    # (inclusive), also if it moves on past zero at once (the event is at the start)
    at_zero = h[..., 0] == 0
    d0, d1 = rates[..., 0] * directions[:, None], rates[..., 1] * directions[:, None]
    forward = (d0 > 0) | ((d0 == 0) & (3.0 * h[..., 1] - dt[:, 0] * d1 > 0))
    before[..., 0] |= at_zero & (inc | ~forward)
    before[..., 0] &= ~sup
    # past zero, or exactly at it and moving on past it (a guard flat at zero -- x = l - h
    # to the last bit while the rope end rests there -- or touching it has not crossed)
    after = (ha > 0) | ((ha == 0) & (rates[..., 1:] * directions[:, None, None] > 0))
    hit = before & after
    hit[..., 0] |= inc & (h[..., 0] > 0)  # already past at the start: happens at once
    # the cubic Hermite interpolant (slopes b = rate dt) cannot exceed
    # max(h0, h1) + 4/27 (|b0| + |b1|): a cheap filter before the exact peak is computed
    ar = np.abs(rates)
    bound = (ar[..., :-1] + ar[..., 1:]) * ((4.0 / 27.0) * dt)
    bound += np.maximum(hb, ha)
    candidates = before & ~after & (bound >= 0)
    hidden = {}
    flat = candidates.ravel().nonzero()[0]  # (np.nonzero on the 3-D array is ten times slower)
    if flat.size:  # only where the guard heads towards zero at an end
        e, i, j = np.unravel_index(flat, candidates.shape)
        scale = directions[e] * dt[i, j]
        peak = _hermite_peak(hb[e, i, j], ha[e, i, j], rates[e, i, j] * scale, rates[e, i, j + 1] * scale)
        hidden = {q: float(s) for q, s in zip(zip(e.tolist(), i.tolist(), j.tolist()), peak) if s == s}
    out = [[] for _ in range(h.shape[1])]
    per_event, n = hit.shape[1] * hit.shape[2], hit.shape[2]
    signs = [(k // per_event, k % per_event // n, k % n) for k in hit.ravel().nonzero()[0].tolist()]
    for e, i, j in sorted(signs + list(hidden)):
        s = hidden.get((e, i, j))  # None: a sign change
        if every[e] or not any(q[1] == e for q in out[i]):
            out[i].append((j, e, s))
    return [sorted(run, key=lambda item: item[0]) for run in out]


def _hermite_peak(h0, h1, b0, b1) -> np.ndarray:
    """Where in (0, 1) the cubic Hermite interpolant (values h, scaled slopes b) reaches its
    largest value if that value is >= 0; NaN elsewhere.  (Scalar code: candidates are few.)"""
    return np.array([_cubic_peak(*q) for q in zip(h0.tolist(), h1.tolist(), b0.tolist(), b1.tolist())])


def _cubic_peak(h0: float, h1: float, b0: float, b1: float) -> float:
    A = 2 * h0 + b0 - 2 * h1 + b1  # h(s) = ((A s + B) s + C) s + h0
    B = -3 * h0 - 2 * b0 + 3 * h1 - b1
    C = b0
    best, top = math.nan, -math.inf
    for s in _stationary_points(A, B, C):
        val = ((A * s + B) * s + C) * s + h0
        if val >= 0 and val > top:
            best, top = s, val
    return best


def hermite_root(t0, t1, h0, h1, d0, d1, iterations: int = 60) -> np.ndarray:
    """First root in (t0, t1) of the cubic Hermite interpolant of h (h0 < 0 <= h1): a first
    guess that the integrator-backed Newton iteration then finishes.  The cubic is split at
    its stationary points; on the first piece where it reaches 0 it is monotone, and Newton,
    safeguarded by the piece's bracket (bisection where a step would leave it), finds it."""
    out = np.empty(len(t0))
    for k, (ta, tb, a0, a1, da, db) in enumerate(zip(np.asarray(t0).tolist(), np.asarray(t1).tolist(),
                                                      np.asarray(h0).tolist(), np.asarray(h1).tolist(),
                                                      np.asarray(d0).tolist(), np.asarray(d1).tolist())):
        dt = tb - ta
        b0, b1 = dt * da, dt * db
        A = 2 * a0 + b0 - 2 * a1 + b1  # h(s) = ((A s + B) s + b0) s + a0
        B = -3 * a0 - 2 * b0 + 3 * a1 - b1

        def cubic(s):
            return ((A * s + B) * s + b0) * s + a0

        lo, hi = 0.0, 1.0
        for stationary in sorted(_stationary_points(A, B, b0)):
            if cubic(stationary) >= 0:  # the first root lies before this point
                hi = stationary
                break
            lo = stationary
        s = 0.5 * (lo + hi)
        for _ in range(iterations):
            val = cubic(s)
            if val < 0:
                lo = s
            else:
                hi = s
            slope = (3 * A * s + 2 * B) * s + b0
            nxt = s - val / slope if slope != 0 else 0.5 * (lo + hi)
            if not lo < nxt < hi:
                nxt = 0.5 * (lo + hi)
            if abs(nxt - s) <= 1e-15 or hi - lo <= 1e-15:
                s = nxt
                break
            s = nxt
        out[k] = ta + s * dt
    return out


def _leaves_zero_forward(h1: float, d0: float, d1: float, dt: float) -> bool:
    """A guard exactly at zero at the start of a bracket: is the start the crossing (the
    guard moves on to the "after" side), or does it first dip back and cross later?  The
    sign of its rate decides; at zero rate, that of the curvature of its cubic Hermite
    interpolant (3 h1 - dt d1 with h0 = h0' = 0), e.g. a rope at rest at x = 0 whose drum
    turns it up for 10 ms before it runs off (case 4 just above the holding torque).
    (:func:`crossings` applies the same rule to whole arrays.)"""
    if d0 != 0:
        return d0 > 0
    return 3.0 * h1 - dt * d1 > 0


def _stationary_points(A: float, B: float, C: float) -> list[float]:
    """Where d/ds ((A s + B) s + C) s = 3 A s^2 + 2 B s + C vanishes inside (0, 1)."""
    if A != 0:
        disc = B * B - 3 * A * C
        if disc < 0:
            return []
        root = math.sqrt(disc)
        cands = [(-B + root) / (3 * A), (-B - root) / (3 * A)]
    else:
        cands = [-C / (2 * B)] if B != 0 else []
    return [s for s in cands if 0 < s < 1]


def locate(evaluate: Callable, t_lo: np.ndarray, t_hi: np.ndarray, h_lo: np.ndarray,
           h_hi: np.ndarray, d_lo: np.ndarray, d_hi: np.ndarray, hi_payload: list,
           tol: np.ndarray, taylor: float = 1e-7, maxiter: int = 40):
    """Locate many crossings h_k(t) = 0 in brackets (t_lo, t_hi], in lockstep.

    ``h`` is the guard times its direction (h_lo < 0 <= h_hi, or h_lo == 0 for a root at
    t_lo), ``d`` its time derivative.  ``evaluate(idx, t)`` integrates brackets ``idx`` to
    times ``t`` and returns ``(h, d, payloads)`` (h is NaN where the integration failed).
    Once a Newton step ``delta = -h/d`` is shorter than ``taylor`` seconds, the crossing is
    taken at ``t + delta``, reached from the evaluated point by a Taylor step.

    Returns ``(t, payloads, deltas, failed)`` per bracket: the crossing time, the payload of
    the point it is reached from (None: the bracket's start), the Taylor step from there, and
    whether an integration failed.
    """
    lo, hi = np.asarray(t_lo, float).tolist(), np.asarray(t_hi, float).tolist()
    hlo, hhi = np.asarray(h_lo, float).tolist(), np.asarray(h_hi, float).tolist()
    tol = np.asarray(tol, float).tolist()
    count = len(lo)
    t_out, payload = list(hi), list(hi_payload)
    delta, failed = [0.0] * count, [False] * count
    dlo, dhi = np.asarray(d_lo, float).tolist(), np.asarray(d_hi, float).tolist()
    at_start = [hlo[k] > 0 or (hlo[k] == 0 and _leaves_zero_forward(hhi[k], dlo[k], dhi[k], hi[k] - lo[k]))
                for k in range(count)]
    done = [at_start[k] or hhi[k] == 0 for k in range(count)]
    for k in range(count):
        if at_start[k]:  # already past at the start, or at zero and moving on past it
            t_out[k], payload[k] = lo[k], None
    guess = hermite_root(t_lo, t_hi, h_lo, h_hi, d_lo, d_hi).tolist()
    width = [hi[k] - lo[k] for k in range(count)]
    slow = [0] * count  # iterations in a row that did not halve the bracket
    for _ in range(maxiter):
        idx = [k for k in range(count) if not done[k]]
        if not idx:
            break
        t = [guess[k] for k in idx]
        h, d, pay = evaluate(np.array(idx), np.array(t))
        for n, (k, tn, hn, dn) in enumerate(zip(idx, t, h.tolist(), d.tolist())):
            if not math.isfinite(hn):
                done[k] = failed[k] = True
                continue
            if hn >= 0:
                hi[k], hhi[k] = tn, hn
            else:
                lo[k], hlo[k] = tn, hn
            step = -hn / dn if dn != 0 and math.isfinite(dn) else math.inf
            if abs(step) <= max(taylor, tol[k]) and lo[k] <= tn + step <= hi[k]:
                done[k] = True
                t_out[k], payload[k], delta[k] = tn + step, pay[n], step
                continue
            if hi[k] - lo[k] <= tol[k]:  # bracket closed without a usable derivative
                done[k] = True
                t_out[k], payload[k], delta[k] = tn, pay[n], 0.0
                continue
            slow[k] = slow[k] + 1 if hi[k] - lo[k] > 0.5 * width[k] else 0
            width[k] = hi[k] - lo[k]
            nxt = tn + step
            if not (lo[k] < nxt < hi[k]):  # Newton left the bracket: secant on it
                nxt = hi[k] - hhi[k] * (hi[k] - lo[k]) / (hhi[k] - hlo[k])
            if slow[k] >= 2 or not (lo[k] < nxt < hi[k]):
                # the secant creeps from one end when the guard is far from linear on the
                # bracket (a rope rising 5 nm before it runs off): bisection then
                nxt, slow[k] = 0.5 * (lo[k] + hi[k]), 0
            guess[k] = nxt
    for k in range(count):
        if not done[k]:  # not converged: no crossing time to report
            failed[k] = True
    t_out, delta, failed = np.array(t_out), np.array(delta), np.array(failed, dtype=bool)
    return t_out, payload, delta, failed
