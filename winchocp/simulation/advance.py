"""How :func:`~winchocp.simulation.driver.simulate_many` advances the runs of one option set:
stretch by stretch, all runs together (stacked or in lockstep,
:mod:`winchocp.simulation.engines`), events located and acted on after each stretch, and
every run held to its work budget.
"""
from __future__ import annotations

import math

import numpy as np

from ..caching import memoized
from ..errors import ParameterError
from ..models import DAE
from ..numerics import Method
from ..results import EventRecord
from .engines import Lockstep
from .events import crossings
from .integrators import pointwise
from .runs import Run
from .stretch_events import (Stretch, _drop_grazes, _locate, _restart_side, _stop_column, _stops_all_grazed,
                             predicted_stretch)

#: most output intervals per span accepted (each costs ~100 bytes per array and run)
MAX_POINTS = 1_000_000
# The work budget of one run, checked after every stretch: a run past one of these ends with
# status "failed" (the budget and its value in the message).  Stretches double, so a steady
# run ends with up to twice the budget.  A paper run takes at most ~750 SUNDIALS steps, 3
# events and 530 points; a threshold's verification runs, ~660 steps over up to 5e4 s.
#: SUNDIALS steps of a run (counted where a stretch is integrated alone): 5-10 s of CPU
#: (case 3 with gr = 0.044 N m, an undamped oscillation about a stall that never ends, ends
#: at t = 2e4 s with IDAS after 6.0e5 steps, 7 s; at 8.2e4 s with CVODES, 7.1e5 steps, 10 s)
MAX_STEPS = 500_000
#: events recorded by a run (each located by Newton): the same oscillation at rtol 1e-5 and
#: n_points 20,000 passes it by t = 1.6e5 s in 6-13 s and 250 MB
MAX_EVENTS = 10_000
#: output points a run keeps: two first stretches at n_points = MAX_POINTS (1.4 GB at the
#: peak, 120 bytes a point kept); a request whose output grid alone (its doubling stretches
#: and torque steps) exceeds it is refused up front
MAX_RUN_POINTS = 2 * MAX_POINTS + 1
#: a run of a batch that has lasted this many first stretches leaves the lockstep and goes
#: on alone, where SUNDIALS' steps are counted (they are not read from a mapped call)
_LOCKSTEP_SPANS = 64
_MIN_SCAN = 200  # events are found on the output grid: never coarser than a stretch / 200
#: stretches per span, the span being the case's default t_end (or t_end if shorter): a long
#: t_end does not coarsen the grid of a short run; later stretches double with the run's
#: length (see Run.span).  Past a terminal event the integrator runs to the end of its
#: stretch harmlessly (x clamped to the rope).
_STRETCHES = 1


@memoized("unit grids", 16)
def _unit_grid(n: int) -> np.ndarray:
    """The output grid of a stretch in scaled time, 0 .. 1 (n intervals); read-only."""
    tau = np.linspace(0.0, 1.0, n + 1)
    tau.flags.writeable = False
    return tau


def _grid_size(n_points: int) -> int:
    """Output intervals per stretch: events are found on this grid."""
    return max(_MIN_SCAN, int(math.ceil(n_points / _STRETCHES)))


# -- the engine -----------------------------------------------------------------------------
def _advance(model, dae: DAE, runs: list[Run], engine: Lockstep, n_points: int) -> None:
    """Advance the runs (of one option set) stretch by stretch, together, until each has
    ended: integrate, locate the events on the stretch, act on them, and end the runs that
    exceed their work budget.  A run that has lasted ``_LOCKSTEP_SPANS`` first stretches goes
    on alone once the others have ended or lasted as long.  With the stacked engine, runs
    whose stop was predicted (:meth:`Stacked.scout`) finish on the predicted interval."""
    stretch = min(runs[0].t_end, model.t_end) / _STRETCHES
    n = _grid_size(n_points)
    flags = (np.array([e.direction for e in dae.events], dtype=float),
             np.array([e.action == "terminal" for e in dae.events]),
             np.array([e.action == "continue" for e in dae.events]))
    tau = _unit_grid(n)
    kept: dict = {}
    while True:
        act = [r for r in runs if r.status is None]
        if not act:
            return
        act = [r for r in act if r.t <= _LOCKSTEP_SPANS * stretch] or act[:1]
        ahead = [r for r in act if r.ahead is not None]
        rest = [r for r in act if r.ahead is None]
        if ahead:
            _settle(model, dae, predicted_stretch(model, dae, ahead, flags[0]), engine, n, flags, predicted=True)
        if rest:
            engine.scout(model, rest, stretch)
            _settle(model, dae, _integrate(model, dae, rest, engine, stretch, tau, flags[0]), engine, n, flags)
        _spend_budget(act, n, kept, engine.method)


def _settle(model, dae: DAE, st: Stretch, engine: Lockstep, n: int, flags: tuple, predicted: bool = False) -> None:
    """Locate the events of a stretch and act on them.  On a ``predicted`` stretch (whose end
    comes from the scout) a run whose predicted stop is not confirmed keeps nothing of it and
    goes on from its start without a prediction."""
    directions, terminal, every = flags
    todo = _crossings_to_locate(dae, st, directions, terminal, every)
    requests, located = _locate_stops(model, dae, engine, st, todo, n, directions)
    by_run = _located_by_run(requests, located, st.errors)
    for i, r in enumerate(st.act):
        found = by_run.get(i, ())
        if predicted and (st.errors[i] is not None
                          or all(dae.events[e].action == "continue" for _, _, e, _ in found)):
            r.ahead, r.unscouted = None, True
        elif st.errors[i] is not None:
            _failed_stretch(r, st.spans[i], engine.method, st.errors[i])
        else:
            _finish_stretch(dae, r, i, st, found)


def _spend_budget(act: list[Run], n: int, kept: dict, method: Method) -> None:
    """End, with status ``failed``, every run of ``act`` still going that has spent its work
    budget (:data:`MAX_STEPS`, :data:`MAX_EVENTS`, :data:`MAX_RUN_POINTS`); ``kept`` holds
    (pieces counted, points kept) by run."""
    for r in act:
        if r.status is not None:
            continue
        seen, points = kept.get(id(r), (0, 0))
        points += sum(piece[0].size for piece in r.pieces[seen:])
        kept[id(r)] = (len(r.pieces), points)
        shorter = "a shorter t_end"
        if r.stats["steps"] > MAX_STEPS:
            spent = f"took {r.stats['steps']:,} {method.name.upper()} steps (MAX_STEPS = {MAX_STEPS:,})"
        elif len(r.events) >= MAX_EVENTS:
            spent = f"recorded {len(r.events):,} events (MAX_EVENTS = {MAX_EVENTS:,})"
        elif points > MAX_RUN_POINTS:
            spent = f"kept {points:,} output points (MAX_RUN_POINTS = {MAX_RUN_POINTS:,})"
            shorter += " or fewer n_points"
        else:
            continue
        r.status = "failed"
        r.message = (f"stopped at t = {r.t:.10g} s of t_end = {r.t_end:g} s: the run {spent}, the work "
                     f"budget of a run (winchocp.simulation.advance); {shorter} keeps within it")


def _integrate(model, dae: DAE, act: list[Run], engine: Lockstep, stretch: float, tau: np.ndarray,
               directions: np.ndarray) -> Stretch:
    """The next stretch of every active run in one mapped call, with the event guards on
    its output grid."""
    n = tau.size - 1
    spans = np.array([r.span(stretch) for r in act])
    t0 = np.array([r.t for r in act])
    P = np.column_stack([r.p(model) + [r.t, s] for r, s in zip(act, spans)])
    x0 = np.column_stack([r.x for r in act])
    X, Z, Q, errors = engine.integrate(n, x0, P, [r.stats for r in act])
    T = t0[:, None] + spans[:, None] * tau  # (B, n+1), column 0 = start
    XX = np.concatenate([x0.T[:, :, None], X], axis=2)  # (B, 2, n+1)
    QQ = np.concatenate([np.zeros((len(act), 1)), Q], axis=1)
    GD = pointwise(dae.guard_values_function, T.ravel(), XX.transpose(1, 0, 2).reshape(2, -1),
                   np.repeat(P[:-2], n + 1, axis=1)).reshape(2, len(dae.events), len(act), n + 1)
    G, D = GD[0], GD[1]
    for i, r in enumerate(act):
        if r.just_fired:
            _restart_side(G[:, i], directions, r.just_fired)
    return Stretch(act, spans, P, X, Z, Q, errors, T, XX, QQ, G, D)


def _crossings_to_locate(dae: DAE, st: Stretch, directions: np.ndarray, terminal: np.ndarray,
                         every: np.ndarray) -> dict:
    """Per run whose stretch succeeded: its crossings ``(column, event, hint)`` on the grid."""
    act = st.act
    ok = [i for i, r in enumerate(act) if st.errors[i] is None]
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
    hits = crossings(st.G[:, sel], st.D[:, sel], np.diff(st.T[sel], axis=1), directions, inclusive, suppress,
                     every)
    # a switch to the mode the run is in is no event (its guard may sit at zero)
    return {i: [q for q in run_hits if not (dae.events[q[1]].action == "switch"
                                            and dae.events[q[1]].to_mode == act[i].mode)]
            for i, run_hits in zip(ok, hits)}


def _locate_stops(model, dae: DAE, engine: Lockstep, st: Stretch, todo: dict, n: int,
                  directions: np.ndarray) -> tuple[list, list]:
    """Locate the crossings of ``todo`` up to each run's first stop: the requests
    ``(run, event, column before the crossing, hint)`` and their locations."""
    requests, located = [], []
    while todo:
        # everything up to the grid interval of the first stopping event; which of the
        # events in that interval comes first is known only once they are located
        batch = []
        for i, rest in todo.items():
            j_stop = _stop_column(rest, dae.events, n)
            batch += [(i, e, j, s) for j, e, s in rest if j <= j_stop]
            todo[i] = [q for q in rest if q[0] > j_stop]
        found = _locate(dae, engine, st, batch, directions)
        _drop_grazes(dae, st, batch, found, engine.rtol, engine.atol, model.t_end, directions)
        requests += batch
        located += found
        # a run whose stopping crossings all turned out grazes looks further on
        grazed = _stops_all_grazed(batch, found, dae.events)
        todo = {i: rest for i, rest in todo.items() if rest and grazed.get(i, False)}
    return requests, located


def _located_by_run(requests: list, located: list, errors: list) -> dict:
    """Per run: its located events ``(t, column, event, location)``; a run whose location
    failed gets an error."""
    by_run: dict[int, list] = {}
    for (i, e, j, _), loc in zip(requests, located):
        if loc is None and errors[i] is None:
            errors[i] = "integrator failure while locating an event"
        elif loc:
            by_run.setdefault(i, []).append((loc[0], j, e, loc))
    return by_run


def _finish_stretch(dae: DAE, r: Run, i: int, st: Stretch, found) -> None:
    """Act on run ``i``'s stretch: record its events, keep its output points up to its
    first stopping event (or all of them), and end the run or switch its mode there."""
    r.started, r.max_span, r.just_fired = True, math.inf, set()
    mine = sorted(found, key=lambda item: item[0])
    stop = next(((j, e, loc) for _, j, e, loc in mine if dae.events[e].action != "continue"), None)
    for te, j, e, loc in mine:
        if stop is not None and te > stop[2][0]:
            break
        if stop is not None and e != stop[1] and dae.events[e].action != "continue":
            continue  # one stopping event: the first (two terminal ones at t = 0, say)
        r.events.append(EventRecord(dae.events[e].name, te, float(loc[1][0]), float(loc[1][1])))
    T, X, Z, Q, QQ, P = st.T, st.X, st.Z, st.Q, st.QQ, st.P
    if stop is None:
        r.keep(T[i, 1:], X[i], r.work + Q[i], P[:-2, i], None if Z is None else Z[i])
        r.t, r.x, r.work = r.target, X[i][:, -1].copy(), r.work + Q[i, -1]
        if r.t >= r.t_end:
            r.status, r.message = "t_end", f"reached t_end = {r.t_end:g} s"
        return
    j, e, (te, xe, we, _) = stop
    r.ahead = None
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


def _failed_stretch(r: Run, span: float, method: Method, err) -> None:
    """After a failed stretch, retry it shorter; give up once it is hopelessly short."""
    r.max_span, r.ahead = span / 8, None
    if r.max_span < 1e-9 * max(1.0, r.t_end):
        r.status = "failed"
        r.message = (f"{method.name.upper()} failed at t = {r.t:.10g} s (x = {r.x[0]:.6g} m, "
                     f"v = {r.x[1]:.6g} m/s): {' '.join(str(err).split())}")


def _check_run_points(model, t_end: float, schedule, n_points: int) -> None:
    """Refuse a request whose output grid alone exceeds :data:`~winchocp.simulation.advance.MAX_RUN_POINTS` points a run:
    the stretches double from the first, min(t_end, the case's t_end), and every torque step
    inside (0, t_end) starts one more; each adds ``_grid_size(n_points)`` points."""
    first = min(t_end, model.t_end) / _STRETCHES
    doublings = 1 if t_end <= first else 1 + math.ceil(math.log2(t_end / first))
    inner = np.zeros(0) if schedule is None else schedule[0][1:-1]   # the breaks that cut a stretch
    cuts = int(np.count_nonzero((inner > 0) & (inner < t_end)))
    n = _grid_size(n_points)
    points = (doublings + cuts) * n + 1
    if points <= MAX_RUN_POINTS:
        return
    budget = f"more than a run keeps (MAX_RUN_POINTS = {MAX_RUN_POINTS:,})"
    if cuts > doublings:
        most = max(0, (MAX_RUN_POINTS - 1) // n - doublings)
        raise ParameterError("torque", f"{cuts} torque steps before t_end = {t_end:g} s start {cuts + doublings} "
                             f"stretches of {n} output intervals each, {points:,} points, {budget}",
                             f"at most {most} torque steps inside (0, t_end) with n_points = {n_points}")
    most = (MAX_RUN_POINTS - 1) // (doublings + cuts)
    raise ParameterError("n_points", f"{n_points} output intervals per stretch over t_end = {t_end:g} s ("
                         f"{doublings + cuts} stretches, each as long as the run before it) make {points:,} "
                         f"points, {budget}", f"n_points <= {most} for this t_end, or a shorter t_end")
