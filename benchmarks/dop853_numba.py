"""A compiled explicit reference for batches of runs: DOP853 in numba (benchmarks only).

The physical limit of a batch of simulations on one core: the four cases' ODEs of
:mod:`reference_odes` (written by hand from docs/model.md; the same scalar functions that
the scipy loop calls, compiled here by numba) integrated by DOP853 with scipy's
coefficients (``scipy.integrate._ivp.dop853_coefficients``) and scipy's algorithm step for
step: its initial step, its embedded 5th/3rd order error estimator and step-size control
(safety 0.9, factors 0.2 .. 10), its dense output of order 7 (the three extra stages
computed only for a step in which a guard changes sign).  Events as the package defines them:
a guard that changes sign across a step, in the event's direction, is located on the dense
output by a safeguarded secant (Illinois) to a few ulps of t; a terminal event ends the run, a
switch (case 2) restarts in the other mode from the located state, a recorded event is kept.
A recorded guard exactly at zero at a (re)start is no crossing; a terminal guard past zero at
a start, or at zero and moving on past it, fires there.

:func:`compile_case` builds one kernel per case (numba compiles it on the first call, a few
seconds); the kernel runs a whole batch in one call and returns arrays.  Needs ``numba``
(``pip install "winchocp[bench]"``).
"""
from __future__ import annotations

import math
import types

import numpy as np
import numba
from scipy.integrate._ivp import dop853_coefficients as dc

import reference_odes as ro

STAGES = dc.N_STAGES  # 12 stages, K[12] = f(t + h, y_new), K[13..15] for the dense output
A = np.ascontiguousarray(dc.A, dtype=float)
B = np.ascontiguousarray(dc.B, dtype=float)
C = np.ascontiguousarray(dc.C, dtype=float)
E3 = np.ascontiguousarray(dc.E3, dtype=float)
E5 = np.ascontiguousarray(dc.E5, dtype=float)
D = np.ascontiguousarray(dc.D, dtype=float)
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0
EXPONENT = -1.0 / 8.0  # error estimator of order 7
#: status codes besides the event indices
T_END, FAILED = -2, -1
MAX_STEPS = 200_000
#: division by zero gives inf or NaN (IEEE) instead of raising: no test before every division
njit = numba.njit(error_model="numpy")


def _compiled_module() -> dict:
    """The functions of :mod:`reference_odes` compiled by numba, calling one another's
    compiled twins (numba resolves a function's globals when it compiles it)."""
    space = dict(vars(ro))
    for name, obj in vars(ro).items():
        if isinstance(obj, types.FunctionType) and obj.__module__ == ro.__name__:
            space[name] = njit(types.FunctionType(obj.__code__, space, name, obj.__defaults__))
    return space


_JIT = _compiled_module()
guard = _JIT["guard"]


def compile_case(case: str):
    """The batch kernel of ``case``: ``kernel(P, modes, t_end, rtol, atol, max_events)`` with
    ``P`` (runs, len(NAMES)) and ``modes`` (runs,) int64 start modes; returns ``(status,
    t_final, y_final (runs, 2), event codes (runs, max_events), event times, event counts,
    steps)``; status is an event index, :data:`T_END` or :data:`FAILED`."""
    spec = ro.SPECS[case]
    acc, extra, omega = (_JIT[f.__name__] for f in (spec.acc, spec.extra, spec.omega))
    n_events = len(ro.EVENTS)
    watched = np.zeros((len(spec.modes), n_events), dtype=np.bool_)
    for mode, events in enumerate(spec.modes):
        watched[mode, list(events)] = True
    direction, kind, target = ro.DIRECTION.copy(), ro.KIND.copy(), ro.TARGET.copy()

    @njit
    def guards(t, y, mode, P, out):
        """Every watched guard times its direction (before a crossing: < 0)."""
        x, v = y[0], y[1]
        a, f, w = acc(t, x, v, mode, P), extra(t, x, v, mode, P), omega(t, x, v, P)
        for e in range(n_events):
            out[e] = direction[e] * guard(e, x, v, a, f, w, P) if watched[mode, e] else -1.0

    @njit
    def rhs(t, y, mode, P, out):
        out[0] = y[1]
        out[1] = acc(t, y[0], y[1], mode, P)

    @njit
    def first_step(t, y, f, mode, P, t_end, rtol, atol, work):
        """scipy's select_initial_step (order 7)."""
        d0 = d1 = 0.0
        for i in range(2):
            s = atol + abs(y[i]) * rtol
            d0 += (y[i] / s) ** 2
            d1 += (f[i] / s) ** 2
        d0, d1 = math.sqrt(d0 / 2), math.sqrt(d1 / 2)
        h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        h0 = min(h0, t_end - t)
        y1 = work[0]
        for i in range(2):
            y1[i] = y[i] + h0 * f[i]
        f1 = work[1]
        rhs(t + h0, y1, mode, P, f1)
        d2 = 0.0
        for i in range(2):
            d2 += ((f1[i] - f[i]) / (atol + abs(y[i]) * rtol)) ** 2
        d2 = math.sqrt(d2 / 2) / h0
        if d1 <= 1e-15 and d2 <= 1e-15:
            h1 = max(1e-6, h0 * 1e-3)
        else:
            h1 = (0.01 / max(d1, d2)) ** (1.0 / 8.0)
        return min(100 * h0, h1, t_end - t)

    @njit
    def stages(first, last, t, y, h, mode, P, K, tmp):
        """Stages K[first..last-1] of the step of size h from (t, y)."""
        for s in range(first, last):
            for i in range(2):
                acc_s = 0.0
                for j in range(s):
                    acc_s += K[j, i] * A[s, j]
                tmp[i] = y[i] + h * acc_s
            rhs(t + C[s] * h, tmp, mode, P, K[s])

    @njit
    def step(t, y, h, mode, P, K, y_new, tmp):
        """One DOP853 step from (t, y) with K[0] = f(t, y): y_new, K[1..12]."""
        stages(1, STAGES, t, y, h, mode, P, K, tmp)
        for i in range(2):
            acc_s = 0.0
            for j in range(STAGES):
                acc_s += K[j, i] * B[j]
            y_new[i] = y[i] + h * acc_s
        rhs(t + h, y_new, mode, P, K[STAGES])

    @njit
    def error_norm(K, h, y, y_new, rtol, atol):
        e5 = e3 = 0.0
        for i in range(2):
            scale = atol + max(abs(y[i]), abs(y_new[i])) * rtol
            s5 = s3 = 0.0
            for j in range(STAGES + 1):
                s5 += K[j, i] * E5[j]
                s3 += K[j, i] * E3[j]
            e5 += (s5 / scale) ** 2
            e3 += (s3 / scale) ** 2
        if e5 == 0.0 and e3 == 0.0:
            return 0.0
        return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * 2)

    @njit
    def dense_setup(t_old, h, y_old, y_new, mode, P, K, F, tmp):
        """The three extra stages and the interpolant's coefficients F (7, 2)."""
        stages(STAGES + 1, STAGES + 4, t_old, y_old, h, mode, P, K, tmp)
        for i in range(2):
            dy = y_new[i] - y_old[i]
            F[0, i] = dy
            F[1, i] = h * K[0, i] - dy
            F[2, i] = 2 * dy - h * (K[STAGES, i] + K[0, i])
            for k in range(4):
                acc_s = 0.0
                for j in range(STAGES + 4):
                    acc_s += D[k, j] * K[j, i]
                F[3 + k, i] = h * acc_s

    @njit
    def dense(t, t_old, h, y_old, F, out):
        s = (t - t_old) / h
        for i in range(2):
            val = 0.0
            for k in range(6, -1, -1):
                val += F[k, i]
                val *= s if (6 - k) % 2 == 0 else 1.0 - s
            out[i] = val + y_old[i]

    @njit
    def locate(e, t_lo, t_hi, h_lo, h_hi, t_old, h, y_old, F, mode, P, y_at, g):
        """First crossing of guard e in [t_lo, t_hi] (h_lo <= 0 <= h_hi) on the dense output."""
        if h_lo == 0.0:  # at zero at the start: the crossing, unless the guard first dips back
            tq = t_lo + 1e-4 * (t_hi - t_lo)
            dense(tq, t_old, h, y_old, F, y_at)
            guards(tq, y_at, mode, P, g)
            if g[e] >= 0.0:
                return t_lo
            t_lo, h_lo = tq, g[e]
        side = 0
        for _ in range(100):
            if t_hi - t_lo <= 4e-16 * max(1.0, abs(t_hi)):
                break
            tm = t_hi - h_hi * (t_hi - t_lo) / (h_hi - h_lo)
            if not t_lo < tm < t_hi:
                tm = 0.5 * (t_lo + t_hi)
            dense(tm, t_old, h, y_old, F, y_at)
            guards(tm, y_at, mode, P, g)
            hm = g[e]
            if hm >= 0.0:
                t_hi, h_hi = tm, hm
                if hm == 0.0:
                    break
                if side == 1:
                    h_lo *= 0.5
                side = 1
            else:
                t_lo, h_lo = tm, hm
                if side == -1:
                    h_hi *= 0.5
                side = -1
        return t_hi

    @njit
    def crossings(t, t_new, h, y, F, g, g_new, before, mode, P, y_at, g_loc, codes, times, n_ev, max_events):
        """The crossings of a step: the first terminal or switch event (index and time, -1 if
        none) and the recorded events before it, appended in order of time."""
        t_stop, stop = np.inf, -1
        for e in range(n_events):
            if before[e] and g_new[e] >= 0.0 and kind[e] != 0:
                te = locate(e, t, t_new, g[e], g_new[e], t, h, y, F, mode, P, y_at, g_loc)
                if te < t_stop:
                    t_stop, stop = te, e
        first = n_ev
        for e in range(n_events):
            if before[e] and g_new[e] >= 0.0 and kind[e] == 0:
                te = locate(e, t, t_new, g[e], g_new[e], t, h, y, F, mode, P, y_at, g_loc)
                if te <= t_stop:
                    if n_ev < max_events:
                        codes[n_ev], times[n_ev] = e, te
                    n_ev += 1
        for a in range(first, min(n_ev, max_events)):  # in order of time
            for b in range(a + 1, min(n_ev, max_events)):
                if times[b] < times[a]:
                    times[a], times[b] = times[b], times[a]
                    codes[a], codes[b] = codes[b], codes[a]
        if stop >= 0:
            if n_ev < max_events:
                codes[n_ev], times[n_ev] = stop, t_stop
            n_ev += 1
        return stop, t_stop, n_ev

    @njit
    def start_state(t, y, mode, P, g, before, restart):
        """Guards at a (re)start: which are on the 'before' side; an index of a terminal
        event already past zero (it fires at once), else -1."""
        guards(t, y, mode, P, g)
        for e in range(n_events):
            before[e] = False
            if not watched[mode, e]:
                continue
            if kind[e] == 1 and g[e] > 0.0:
                return e
            if g[e] < 0.0 or (g[e] == 0.0 and kind[e] == 1):
                before[e] = True
            elif g[e] == 0.0 and kind[e] == 2 and not restart:
                before[e] = True
        return -1

    @njit
    def one_run(P, mode, t_end, rtol, atol, codes, times, max_events, y_out, ws):
        K, F, g, g_new, g_loc, before, y, y_new, f, tmp, y_at, work = ws
        t, n_ev, steps = 0.0, 0, 0
        y[0], y[1] = P[ro.X0], P[ro.V0]
        restart = False
        while True:  # one pass per mode
            fired = start_state(t, y, mode, P, g, before, restart)
            if fired >= 0:
                if n_ev < max_events:
                    codes[n_ev], times[n_ev] = fired, t
                n_ev += 1
                y_out[0], y_out[1] = y[0], y[1]
                return fired, t, n_ev, steps
            if t >= t_end:  # a switch exactly at t_end
                break
            rhs(t, y, mode, P, f)
            h_abs = first_step(t, y, f, mode, P, t_end, rtol, atol, work)
            switched = False
            while t < t_end and not switched:
                for i in range(2):
                    K[0, i] = f[i]
                rejected = False
                while True:
                    min_step = 10 * max(abs(t) * 2.220446049250313e-16, 5e-324)  # 10 ulp of t
                    if h_abs < min_step or steps >= MAX_STEPS:
                        y_out[0], y_out[1] = y[0], y[1]
                        return FAILED, t, n_ev, steps
                    t_new = min(t + h_abs, t_end)
                    h = t_new - t
                    step(t, y, h, mode, P, K, y_new, tmp)
                    err = error_norm(K, h, y, y_new, rtol, atol)
                    if err < 1.0:
                        factor = MAX_FACTOR if err == 0.0 else min(MAX_FACTOR, SAFETY * err ** EXPONENT)
                        if rejected:
                            factor = min(1.0, factor)
                        h_abs = abs(h) * factor
                        break
                    h_abs = abs(h) * max(MIN_FACTOR, SAFETY * err ** EXPONENT)
                    rejected = True
                steps += 1
                guards(t_new, y_new, mode, P, g_new)
                crossed = False
                for e in range(n_events):
                    if before[e] and g_new[e] >= 0.0:
                        crossed = True
                if crossed:
                    dense_setup(t, h, y, y_new, mode, P, K, F, tmp)
                    stop, t_stop, n_ev = crossings(t, t_new, h, y, F, g, g_new, before, mode, P, y_at, g_loc,
                                                   codes, times, n_ev, max_events)
                    if stop >= 0:
                        dense(t_stop, t, h, y, F, y_at)
                        t = t_stop
                        y[0], y[1] = y_at[0], y_at[1]
                        if kind[stop] == 1:
                            y_out[0], y_out[1] = y[0], y[1]
                            return stop, t, n_ev, steps
                        mode, switched, restart = target[stop], True, True
                        continue
                t = t_new
                for i in range(2):
                    y[i], f[i] = y_new[i], K[STAGES, i]
                for e in range(n_events):
                    g[e] = g_new[e]
                    before[e] = g_new[e] < 0.0
            if not switched:
                break
        y_out[0], y_out[1] = y[0], y[1]
        return T_END, t, n_ev, steps

    @njit
    def kernel(P, modes, t_end, rtol, atol, max_events):
        n = P.shape[0]
        status = np.empty(n, dtype=np.int64)
        t_final = np.empty(n)
        y_final = np.empty((n, 2))
        codes = np.full((n, max_events), -1, dtype=np.int64)
        times = np.full((n, max_events), np.nan)
        counts = np.empty(n, dtype=np.int64)
        steps = np.empty(n, dtype=np.int64)
        ws = (np.empty((STAGES + 4, 2)), np.empty((7, 2)), np.empty(n_events), np.empty(n_events),
              np.empty(n_events), np.empty(n_events, dtype=np.bool_), np.empty(2), np.empty(2), np.empty(2),
              np.empty(2), np.empty(2), np.empty((2, 2)))
        for k in range(n):
            status[k], t_final[k], counts[k], steps[k] = one_run(P[k], modes[k], t_end, rtol, atol, codes[k],
                                                                 times[k], max_events, y_final[k], ws)
        return status, t_final, y_final, codes, times, counts, steps

    return kernel


def events_of(codes, times, count) -> list[tuple[str, float]]:
    """One run's events as (name, t), in order (at most the recorded ``max_events``)."""
    return [(ro.EVENTS[int(c)], float(t)) for c, t in zip(codes[:count], times[:count])]


def status_name(code: int) -> str:
    """The status of a run: the terminal event's name, ``t_end`` or ``failed``."""
    return {T_END: "t_end", FAILED: "failed"}.get(int(code)) or ro.EVENTS[int(code)]
