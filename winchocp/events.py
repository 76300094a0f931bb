"""Event detection on an output grid and vectorised root refinement.

CasADi's own integrator events are experimental (and reported not to fire with IDAS), so
events are located here: guards are evaluated on the integrator's output grid, a sign change
in the event's direction brackets the crossing, and the Illinois variant of regula falsi
refines it by re-integrating from the grid point before the crossing.  The refinement runs in
lockstep over many brackets so that one mapped integrator call serves a whole batch.
"""
from __future__ import annotations

from typing import Callable

import numpy as np


def crossings(guards: np.ndarray, directions: np.ndarray, inclusive: np.ndarray) -> list[tuple[int, int]]:
    """Where each event guard first crosses zero in its direction.

    ``guards`` is (events, points); column 0 is the start of the stretch.  A crossing between
    columns j and j+1 needs the guard strictly on the "before" side at j and on or past zero at
    j+1 (so a guard left exactly at zero by a previous event does not fire again).  Where
    ``inclusive[e]`` is true, a guard exactly at zero at column 0 counts as "before" (used for
    terminal events at the start of a run, e.g. x0 = 0 with the rope running off).
    Returns ``(j, e)`` pairs sorted by j.
    """
    h = guards * directions[:, None]  # before: h < 0, after: h >= 0
    before = h[:, :-1] < 0
    before[:, 0] |= inclusive & (h[:, 0] == 0)
    hit = before & (h[:, 1:] >= 0)
    out = []
    for e in range(h.shape[0]):
        idx = np.flatnonzero(hit[e])
        if idx.size:
            out.append((int(idx[0]), e))
    return sorted(out)


def illinois(evaluate: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, object]],
             width: np.ndarray, h_lo: np.ndarray, h_hi: np.ndarray, h_hi_payload,
             xtol: np.ndarray, maxiter: int = 80):
    """Find roots of many scalar functions h_k(s) on brackets [0, width_k], in lockstep.

    ``h_lo < 0 <= h_hi`` (or ``h_lo == 0``, a root at 0).  ``evaluate(idx, s)`` returns the
    values h at ``s`` for the brackets ``idx`` and a payload (the integrated state) indexed
    like ``idx``; ``h_hi_payload`` is the payload at ``width``, a list per bracket.
    Returns ``(s, payload, iterations)``: for each bracket the upper end of the final bracket
    (where the event has happened) and its payload.  A root exactly at 0 returns s = 0 and
    payload None (the caller uses the starting state).
    """
    lo = np.zeros_like(width)
    hi = width.astype(float).copy()
    h_lo, h_hi = h_lo.astype(float).copy(), h_hi.astype(float).copy()
    payload = list(h_hi_payload)
    side = np.zeros(width.shape, dtype=int)
    at_zero = h_lo == 0
    hi[at_zero] = 0.0
    for k in np.flatnonzero(at_zero):
        payload[k] = None
    it = 0
    for it in range(1, maxiter + 1):
        active = ~at_zero & (hi - lo > xtol) & (h_hi != 0)
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        s = hi[idx] - h_hi[idx] * (hi[idx] - lo[idx]) / (h_hi[idx] - h_lo[idx])
        mid = 0.5 * (lo[idx] + hi[idx])
        bad = ~np.isfinite(s) | (s <= lo[idx]) | (s >= hi[idx])
        s = np.where(bad, mid, s)
        h, pay = evaluate(idx, s)
        for n, k in enumerate(idx):
            if h[n] >= 0:
                hi[k], h_hi[k], payload[k] = s[n], h[n], pay[n]
                if side[k] == 1:
                    h_lo[k] *= 0.5
                side[k] = 1
            else:
                lo[k], h_lo[k] = s[n], h[n]
                if side[k] == -1:
                    h_hi[k] *= 0.5
                side[k] = -1
    return hi, payload, it
