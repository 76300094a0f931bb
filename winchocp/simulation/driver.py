"""Simulation of a case with SUNDIALS: IDAS on the DAE, CVODES on its ODE form.

A run advances in stretches (all of ``t_end``, cut at torque breaks and events) through the cached
integrators of :mod:`winchocp.integrators`.  After each stretch the event guards are checked
on the output grid; crossings are located (:mod:`winchocp.events`) and acted on: a terminal
event ends the run, a switch changes the model's mode (case 2) and restarts from the event,
other events are recorded.  :func:`simulate_many` advances many parameter sets in lockstep,
one mapped integrator call per stretch; :func:`simulate` is the single-run case of it.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from .. import checks
from ..errors import IntegrationError, ParameterError
from .events import crossings, locate
from ..numerics import buffered
from .integrators import METHODS, integrator, pointwise, run_batch
from ..models import DAE, get_model
from .parallel import parallel_map, worker_count
from ..results.trajectory import (ARRAY_FIELDS, EventRecord, SolverStats, Trajectory, pack_trajectories,
                                 unpack_trajectories)

#: smallest absolute tolerance accepted (m, m/s): far below any physical use
ATOL_MIN = 1e-30
#: smallest relative tolerance accepted: ~50 unit round-offs (2.2e-16); below it the error
#: test cannot be passed in double precision (IDAS failed from 1e-16 on and at 1e-15 on
#: cases 2-4; both methods run every case at 1e-14)
RTOL_MIN = 1e-14
#: most output intervals per span accepted (each costs ~100 bytes per array and run)
MAX_POINTS = 1_000_000
_MIN_SCAN = 200  # events are found on the output grid: never coarser than a stretch / 200
#: stretches per span, the span being the case's default t_end (or t_end if shorter): a long
#: t_end does not coarsen the grid of a short run; later stretches double with the run's
#: length (see _Run.span).  Past a terminal event the integrator runs to the end of its
#: stretch harmlessly (x clamped to the rope).
_STRETCHES = 1


@dataclass
class _Run:
    """Mutable state of one run while it advances."""

    values: dict
    options: dict
    breaks: np.ndarray  # M = torques[i] on [breaks[i], breaks[i+1]), the last one held
    torques: np.ndarray
    t_end: float
    x: np.ndarray
    mode: int
    t: float = 0.0
    work: float = 0.0
    started: bool = False
    target: float = 0.0
    max_span: float = math.inf
    just_fired: set = field(default_factory=set)
    status: str | None = None
    message: str = ""
    pieces: list = field(default_factory=list)  # (t, X, W, p, Z) of stored output points
    events: list = field(default_factory=list)
    stats: dict = field(default_factory=lambda: dict(integrator_calls=0, steps=0, rhs_evals=0, jac_evals=0))
    schedule: bool = False  # the torque comes from a schedule, not from M

    def p(self, model) -> list[float]:
        seg = int(np.searchsorted(self.breaks, self.t, side="right") - 1)
        vals = dict(self.values, M=float(self.torques[min(seg, len(self.torques) - 1)]))
        return model.p_vector(vals, self.mode)

    def span(self, stretch: float) -> float:
        """Length of the next stretch: ``stretch``, or the time the run has lasted if longer
        (a long run costs stretches in proportion to log(t_end), not t_end, and its grid
        stays dense relative to its length), cut at the next torque break and at t_end."""
        while True:
            seg = int(np.searchsorted(self.breaks, self.t, side="right") - 1)
            nxt = self.breaks[seg + 1] if seg + 1 < len(self.breaks) - 1 else self.t_end
            end = min(self.t + min(max(stretch, self.t), self.max_span), nxt, self.t_end)
            if end < self.t_end and end - self.t < 1e-12 * max(1.0, abs(end)):
                self.t = end  # within round-off of a torque break: land on it exactly
                continue
            self.target = end
            return end - self.t

    def keep(self, t, X, W, p, Z=None) -> None:
        """Store output points with the parameter vector ``p`` they were integrated with;
        ``Z`` is the integrator's own S at them (None where it has none)."""
        t = np.atleast_1d(t)
        self.pieces.append((t, np.reshape(X, (2, -1)), np.atleast_1d(W), p,
                            None if Z is None else np.broadcast_to(Z, t.shape)))


def _torque_schedule(torque) -> tuple[np.ndarray, np.ndarray]:
    try:
        raw = [np.asarray(torque[0]), np.asarray(torque[1])]
        # strings ("50") and bools are no torques (astype would convert them)
        if not all(a.dtype.kind in "iuf" or (a.dtype.kind == "O" and all(map(checks.is_number, a.ravel())))
                   for a in raw):
            raise TypeError
        breaks, values = (a.astype(float) for a in raw)
    except (TypeError, ValueError, IndexError, KeyError):
        breaks = values = np.zeros(0)
    ok = (breaks.ndim == 1 and breaks.size >= 2 and values.shape == (breaks.size - 1,)
          and np.all(np.diff(breaks) > 0) and np.all(np.isfinite(values)) and breaks[0] == 0
          and np.all(np.isfinite(breaks)))
    if not ok:
        raise ParameterError("torque", "expected (t_breaks, values): finite t_breaks increasing from 0, "
                             "one finite torque per interval", "len(values) == len(t_breaks) - 1")
    return breaks, values


# -- public API -----------------------------------------------------------------------------
def simulate(case, params: Mapping[str, Any] | None = None, *, method: str = "idas",
             t_end: float | None = None, rtol: float = 1e-10, atol: float = 1e-12,
             torque: tuple[Sequence[float], Sequence[float]] | None = None,
             n_points: int = 400, raise_on_failure: bool = True) -> Trajectory:
    """Simulate one case from its initial state until a terminal event or ``t_end``.

    ``case``: ``ex1`` .. ``ex4`` or an alias.  ``params`` maps parameter and option names
    (``winchocp cases`` lists them) to values; missing ones take the paper's data.
    ``method``: ``idas`` (the DAE, S algebraic) or ``cvodes`` (the ODE form), in any letter
    case.  ``rtol`` (1e-14 .. 1) and ``atol`` (m and m/s, 1e-30 .. 1): the integrator's
    relative and absolute tolerances.  ``t_end`` (s) defaults per case.  ``torque=(t_breaks, values)`` replaces the constant
    torque ``M`` by a piecewise-constant one (``values[i]`` on ``[t_breaks[i], t_breaks[i+1])``,
    the last value held; ``t_end`` then defaults to ``t_breaks[-1]``).  ``n_points``: output
    intervals per span of the case's default ``t_end`` (or of ``t_end`` if shorter); values
    below 200 give 200 (events are detected on this grid; the points of a terminal event and of
    mode switches are added, recorded events are in ``events``).  An integrator failure raises
    :class:`~winchocp.errors.IntegrationError` carrying the partial trajectory
    (``raise_on_failure=False`` returns it with status ``failed``).
    """
    raise_on_failure = checks.flag("raise_on_failure", raise_on_failure)
    traj = simulate_many(case, [{} if params is None else params], method=method, t_end=t_end, rtol=rtol,
                         atol=atol, torque=torque, n_points=n_points)[0]
    if traj.status == "failed" and raise_on_failure:
        raise IntegrationError(traj.message, traj.t_final, traj)
    return traj


def simulate_many(case, param_sets: Sequence[Mapping[str, Any]], *, method: str = "idas",
                  t_end: float | None = None, rtol: float = 1e-10, atol: float = 1e-12,
                  torque: tuple[Sequence[float], Sequence[float]] | None = None,
                  n_points: int = 400, workers: int | Callable = 1) -> list[Trajectory]:
    """Simulate many parameter sets of one case at once; failures are returned as data.

    ``param_sets``: a sequence of ``params`` mappings (a bad entry is named by its index);
    ``method``, ``t_end``, ``rtol``, ``atol``, ``torque`` and ``n_points`` as in
    :func:`simulate`, the same for every run.  Runs that share an option set advance in lockstep, one mapped integrator call per
    stretch.  ``workers`` > 1 (or -1: every core) splits the batch over that many
    processes (at least 32 runs each; they stay alive for the next batch:
    :mod:`winchocp.parallel`); a map-like callable is
    used as ``workers(function, chunks)``.  Returns one :class:`Trajectory` per entry of
    ``param_sets``, in order; the trajectories do not depend on ``workers``, the solver
    statistics of a batch with failures may (a failed mapped call is redone run by run).
    """
    model = get_model(case)
    method = method.lower() if isinstance(method, str) else method  # as case and option names
    if method not in METHODS:
        raise ParameterError("method", f"{method!r} is not a known integrator", " or ".join(METHODS))
    rtol = checks.number("rtol", rtol, RTOL_MIN, 1.0, high_open=True, allowed=f"a number with {RTOL_MIN:g} "
                         "<= rtol < 1", below="is below what double precision resolves")
    # IDAS was seen never to return below atol ~1e-200 (case 1)
    atol = checks.number("atol", atol, ATOL_MIN, 1.0, high_open=True,
                         allowed=f"a number with {ATOL_MIN:g} <= atol < 1",
                         below="is below what the integrators resolve on these states (metres and m/s)")
    schedule = None if torque is None else _torque_schedule(torque)
    if t_end is None:
        t_end = model.t_end if schedule is None else float(schedule[0][-1])
    t_end = checks.number("t_end", t_end, 0.0, math.inf, low_open=True, high_open=True,
                          allowed="a finite number with t_end > 0 (s)")
    n_points = checks.integer("n_points", n_points, 2, MAX_POINTS)
    if isinstance(param_sets, (Mapping, str, bytes)) or not isinstance(param_sets, Iterable):
        raise ParameterError("param_sets", f"{type(param_sets).__name__} is not a sequence of parameter "
                             "mappings", "a list of mappings, e.g. [{'M': 50}, {'M': 60}]")
    param_sets = list(param_sets)  # read once (it may be an iterator)
    resolved = []
    for k, params in enumerate(param_sets):  # bad input raises here, naming the entry of a batch
        try:
            resolved.append(model.resolve(params))
        except ParameterError as err:
            if len(param_sets) == 1:
                raise
            raise ParameterError(err.name, f"{err.message} (param_sets[{k}])", err.allowed) from None
    workers = worker_count(workers)
    if workers != 1:
        for key in {model.option_key(options) for _, options in resolved}:  # inherited by forked workers
            for n in (_grid_size(n_points), 1):
                integrator(model.dae(dict(key)), method, rtol, atol, n)
        job = functools.partial(_serial_batch, case, method=method, t_end=t_end, rtol=rtol, atol=atol,
                                torque=torque, n_points=n_points)
        return parallel_map(job, param_sets, workers, unpack=unpack_trajectories)
    runs, groups = [], {}
    for values, options in resolved:
        dae = model.dae(options)
        x0 = np.array([values["x0"], values["v0"]])
        breaks, torques = schedule or (np.array([0.0, t_end]), np.array([values["M"]]))
        start = dict(values, M=float(torques[0]))  # the torque of the start, a schedule's first one
        upward = lambda: float(buffered(dae.acceleration_function)(0.0, x0, 0.0, model.p_vector(start, 1))[0][0, 0])  # noqa: E731
        mode = dae.initial_mode(values, x0[0], x0[1], upward)
        run = _Run(values, options, breaks, torques, t_end, x0, mode, schedule=schedule is not None)
        run.keep(0.0, x0, 0.0, run.p(model))
        runs.append(run)
        groups.setdefault(model.option_key(options), []).append(run)
    done = {}
    for key, members in groups.items():
        dae = model.dae(dict(key))
        _advance(model, dae, members, method, rtol, atol, n_points)
        done.update(zip(map(id, members), _assemble(model, dae, members, method, rtol, atol)))
    return [done[id(r)] for r in runs]


def _serial_batch(case, param_sets, **settings) -> tuple:
    """One worker's share of a parallel :func:`simulate_many`, packed for the way back."""
    return pack_trajectories(simulate_many(case, param_sets, workers=1, **settings))


@functools.lru_cache(maxsize=16)
def _unit_grid(n: int) -> np.ndarray:
    """The output grid of a stretch in scaled time, 0 .. 1 (n intervals); read-only."""
    tau = np.linspace(0.0, 1.0, n + 1)
    tau.flags.writeable = False
    return tau


def _grid_size(n_points: int) -> int:
    """Output intervals per stretch: events are found on this grid."""
    return max(_MIN_SCAN, int(math.ceil(n_points / _STRETCHES)))


# -- the engine -----------------------------------------------------------------------------
def _guards(dae: DAE, t, X, P):
    """At columns (t, X, P): guards (E, N), their rates (E, N), x' (2, N), x'' (2, N), power (N)."""
    out = pointwise(dae.event_function, t, X, P)
    e = len(dae.events)
    return out[:e], out[e:2 * e], out[2 * e:2 * e + 2], out[2 * e + 2:2 * e + 4], out[-1]


def _advance(model, dae: DAE, runs: list[_Run], method, rtol, atol, n_points) -> None:
    stretch = min(runs[0].t_end, model.t_end) / _STRETCHES
    n = _grid_size(n_points)
    f_grid = integrator(dae, method, rtol, atol, n)
    f_step = integrator(dae, method, rtol, atol, 1)
    directions = np.array([e.direction for e in dae.events], dtype=float)
    terminal = np.array([e.action == "terminal" for e in dae.events])
    every = np.array([e.action == "continue" for e in dae.events])
    tau = _unit_grid(n)
    while True:
        act = [r for r in runs if r.status is None]
        if not act:
            return
        spans = np.array([r.span(stretch) for r in act])
        t0 = np.array([r.t for r in act])
        P = np.column_stack([r.p(model) + [r.t, s] for r, s in zip(act, spans)])
        x0 = np.column_stack([r.x for r in act])
        X, Z, Q, errors = run_batch(f_grid, dae, method, x0, P, [r.stats for r in act])
        T = t0[:, None] + spans[:, None] * tau  # (B, n+1), column 0 = start
        XX = np.concatenate([x0.T[:, :, None], X], axis=2)  # (B, 2, n+1)
        QQ = np.concatenate([np.zeros((len(act), 1)), Q], axis=1)
        GD = pointwise(dae.guard_values_function, T.ravel(), XX.transpose(1, 0, 2).reshape(2, -1),
                       np.repeat(P[:-2], n + 1, axis=1)).reshape(2, len(dae.events), len(act), n + 1)
        G, D = GD[0], GD[1]
        for i, r in enumerate(act):
            if r.just_fired:
                _restart_side(G[:, i], directions, r.just_fired)
        ok = [i for i, r in enumerate(act) if errors[i] is None]
        n_ev = len(dae.events)
        inclusive = np.zeros((len(ok), n_ev), dtype=bool)
        suppress = np.zeros((len(ok), n_ev), dtype=bool)
        for k, i in enumerate(ok):
            # a terminal guard already past zero at the start of a stretch ends the run there:
            # at the start of the run (x0 = 0 paying out, slack from the start) and at a
            # torque step or mode switch that makes it jump (a step to -500 N m: slack at once)
            inclusive[k] = terminal
            for e in act[i].just_fired:
                suppress[k, e] = True
        sel = slice(None) if len(ok) == len(act) else ok  # a slice as a rule: views, not copies
        hits = crossings(G[:, sel], D[:, sel], np.diff(T[sel], axis=1), directions, inclusive, suppress, every)
        # a switch to the mode the run is in is no event (its guard may sit at zero)
        todo = {i: [q for q in run_hits if not (dae.events[q[1]].action == "switch"
                                                and dae.events[q[1]].to_mode == act[i].mode)]
                for i, run_hits in zip(ok, hits)}
        requests, located = [], []  # (run, event, column before the crossing, hint); result
        while todo:
            # everything up to the grid interval of the first stopping event; which of the
            # events in that interval comes first is known only once they are located
            batch = []
            for i, rest in todo.items():
                j_stop = _stop_column(rest, dae.events, n)
                batch += [(i, e, j, s) for j, e, s in rest if j <= j_stop]
                todo[i] = [q for q in rest if q[0] > j_stop]
            found = _locate(dae, method, f_step, act, batch, T, XX, QQ, P, G, D, directions)
            _drop_grazes(dae, batch, found, P, rtol, atol, act, model.t_end, G, directions)
            requests += batch
            located += found
            # a run whose stopping crossings all turned out grazes looks further on
            grazed = _stops_all_grazed(batch, found, dae.events)
            todo = {i: rest for i, rest in todo.items() if rest and grazed.get(i, False)}
        by_run: dict[int, list] = {}
        for (i, e, j, _), loc in zip(requests, located):
            if loc is None and errors[i] is None:
                errors[i] = "integrator failure while locating an event"
            elif loc:
                by_run.setdefault(i, []).append((loc[0], j, e, loc))
        for i, r in enumerate(act):
            if errors[i] is not None:
                _failed_stretch(r, spans[i], method, errors[i])
                continue
            r.started, r.max_span, r.just_fired = True, math.inf, set()
            mine = sorted(by_run.get(i, ()), key=lambda item: item[0])
            stop = next(((j, e, loc) for _, j, e, loc in mine if dae.events[e].action != "continue"), None)
            for te, j, e, loc in mine:
                if stop is not None and te > stop[2][0]:
                    break
                if stop is not None and e != stop[1] and dae.events[e].action != "continue":
                    continue  # one stopping event: the first (two terminal ones at t = 0, say)
                r.events.append(EventRecord(dae.events[e].name, te, float(loc[1][0]), float(loc[1][1])))
            if stop is None:
                r.keep(T[i, 1:], X[i], r.work + Q[i], P[:-2, i], None if Z is None else Z[i])
                r.t, r.x, r.work = r.target, X[i][:, -1].copy(), r.work + Q[i, -1]
                if r.t >= r.t_end:
                    r.status, r.message = "t_end", f"reached t_end = {r.t_end:g} s"
                continue
            j, e, (te, xe, we, _) = stop
            keep = T[i, 1:j + 1] < te
            r.keep(T[i, 1:j + 1][keep], X[i][:, :j][:, keep], r.work + Q[i, :j][keep], P[:-2, i],
                   None if Z is None else Z[i, :j][keep])
            r.work += QQ[i, j] + we
            r.keep(te, xe, r.work, P[:-2, i])
            r.t, r.x = te, xe.copy()
            spec = dae.events[e]
            if spec.action == "terminal":
                r.status, r.message = spec.name, f"{spec.description} at t = {te:.10g} s"
            else:
                r.mode, r.just_fired = spec.to_mode, {e}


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


def _drop_grazes(dae: DAE, requests: list, located: list, P, rtol: float, atol: float, act,
                 span: float, G: np.ndarray, directions: np.ndarray) -> None:
    """Position crossings that the integration cannot tell from staying on the bound are
    dropped (marked False, as an unconfirmed hidden excursion):

    - a graze (events with ``grazes``: x reaching 0, ``rope_unwound``): met with the
      acceleration already turning x back, so slowly that x would go past the bound by no
      more than the integration tolerance of x (v^2 / 2|a| <= 10 (atol + rtol l)): which side
      the computed x ends up on is decided by the integration error.  The case: a
      time-reversible oscillation from rest at x0 = 0 (case 3 just above m g r0) returns to
      x = 0 with v = 0 exactly, and CVODES at rtol 1e-10 took the return for rope_unwound in
      18 of 33 random sets.
    - a rest on the bound (every position event): speed and acceleration so small that x
      would not move past it by that tolerance in the rest of the run (|v| T + |a| T^2 / 2,
      T = t_end - t, at least ``span``, the case's default t_end: a crossing in the last
      nanosecond of a run is still one), and the integrated guard ``G`` not past the bound
      by that tolerance at any later point of the stretch (case 4 from rest at x = 0 with
      M = m g r0: v = a = 0 there, but the growing radius pulls the rope off at once).  The case: case 4 fully wound at rest with M = 0, where round-off
      speeds of 1e-16 m/s ended the run with fully_wound at the first grid point (0.05 s with
      IDAS, 0.033 s with CVODES; an independent fuzz).
    - likewise a speed crossing (``speed`` events: ``stalled``) with an acceleration that
      would not change v by its tolerance in the rest of the run (|a| T <= 10 atol), nor
      does the integrated v later in the stretch: the same rope at rest, where IDAS's
      round-off speeds crossed 0 and made a 'stall'."""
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
        d, v, a = spec.direction, xd[0, n], xd[1, n]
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


def _locate(dae, method, f_step, act, requests, T, XX, QQ, P, G, D, directions):
    """Locate every requested crossing: (t, x, work since the grid point, x' there or None),
    None on failure."""
    if not requests:
        return []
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
        X1, _, Q1, errors = run_batch(f_step, dae, method, x_lo[:, idx], pp, [act[k].stats for k in ri[idx]],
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
    out = []
    for k, pay in enumerate(payload):
        if not real[k]:
            out.append(False)  # a hidden excursion that the integration did not confirm
        elif failed[k] or pre_failed[k]:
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


def _failed_stretch(r: _Run, span: float, method: str, err) -> None:
    """After a failed stretch, retry it shorter; give up once it is hopelessly short."""
    r.max_span = span / 8
    if r.max_span < 1e-9 * max(1.0, r.t_end):
        r.status = "failed"
        r.message = (f"{method.upper()} failed at t = {r.t:.10g} s (x = {r.x[0]:.6g} m, "
                     f"v = {r.x[1]:.6g} m/s): {' '.join(str(err).split())}")


def _assemble(model, dae: DAE, runs: list[_Run], method, rtol, atol) -> list[Trajectory]:
    """Turn finished runs into Trajectories; the outputs of all runs in one evaluation.

    S at the output points comes from the algebraic equation at the integrated state, as DAE
    codes do at output times (IDAS's interpolated S is consistent only to about rtol |S|;
    how far it was is kept in ``stats.interpolated_alg_residual``).
    """
    pieces = [pc for r in runs for pc in r.pieces]
    sizes = [sum(pc[0].size for pc in r.pieces) for r in runs]
    t = np.concatenate([pc[0] for pc in pieces])
    X = np.concatenate([pc[1] for pc in pieces], axis=1)
    W = np.concatenate([pc[2] for pc in pieces])
    P = np.repeat(np.column_stack([pc[3] for pc in pieces]), [pc[0].size for pc in pieces], axis=1)
    own = np.concatenate([np.full(pc[0].size, np.nan) if pc[4] is None else pc[4] for pc in pieces])
    out = pointwise(dae.assembly_function, t, X, P)
    own_alg = np.zeros(t.size)
    if method == "idas":
        has = np.isfinite(own)
        own_alg[has] = pointwise(dae.alg_function, t[has], X[:, has], P[:, has], own[has].reshape(1, -1)).ravel()
    names = ("S", "alg") + dae.output_names
    result, start = [], 0
    for r, size in zip(runs, sizes):
        sl = slice(start, start + size)
        start += size
        o = dict(zip(names, out[:, sl]))
        extra = {k: v for k, v in o.items() if k not in ARRAY_FIELDS and k != "alg"}
        extra["work"] = W[sl]
        energy_error = None
        if dae.has_energy:
            with np.errstate(all="ignore"):  # overflowing values of a failed run: NaN, quietly
                energy = o["kinetic"] + o["potential"]
                energy_error = float(np.max(np.abs(W[sl] - (energy - energy[0]))))
        params = dict(r.values)
        if r.schedule:  # the torque of a schedule, not M: its value if it has one, else None
            params["M"] = float(r.torques[0]) if len(r.torques) == 1 else None
        result.append(Trajectory(
            case=model.name, method=method, params=params, options=dict(r.options),
            t=t[sl], x=X[0, sl], v=X[1, sl], S=o["S"], omega=o["omega"], r=o["r"], ms=o["ms"],
            mb=o["mb"], a=o["a"], taut=o["taut"], mode=P[-1, sl].astype(int), events=tuple(r.events),
            status=r.status or "t_end", message=r.message,
            max_alg_residual=float(np.max(np.abs(o["alg"]))), energy_balance_error=energy_error,
            stats=SolverStats(**r.stats, interpolated_alg_residual=float(np.max(np.abs(own_alg[sl])))),
            rtol=rtol, atol=atol, extra=extra))
    return result
