"""Simulation of a case with SUNDIALS: IDAS on the DAE, CVODES on its ODE form.

A run advances in stretches (all of ``t_end``, cut at torque breaks and events) through the
cached integrators of :mod:`winchocp.simulation.integrators`.  After each stretch the event
guards are checked on the output grid; crossings are located
(:mod:`winchocp.simulation.stretch_events`) and acted on: a terminal event ends the run, a
switch changes the model's mode (case 2) and restarts from the event, other events are
recorded.  :func:`simulate_many` advances many parameter sets in lockstep, one mapped
integrator call per stretch; :func:`simulate` is the single-run case of it.
"""
from __future__ import annotations

import functools
import math
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from .. import checks, interrupts
from ..caching import memoized
from ..checks import ATOL_MIN, RTOL_MIN
from ..errors import IntegrationError, ParameterError
from ..models import DAE, get_model
from ..numerics import Method, buffered, get_method
from ..results import EventRecord, RunSummary, Trajectory, pack_trajectories, unpack_trajectories
from .events import crossings
from .integrators import integrator, pointwise, run_batch
from .parallel import parallel_map, worker_count
from .runs import Run, assemble
from .stretch_events import Stretch, _drop_grazes, _locate, _restart_side, _stop_column, _stops_all_grazed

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
#: what :func:`simulate_many` returns per run (``keep``)
KEEP = ("trajectory", "summary")
#: runs per chunk of a ``keep="summary"`` batch: each chunk is simulated in lockstep and reduced
#: to its summaries before the next starts.  While it advances a chunk holds ~250 KB a run
#: (case 1, n_points 400); 100 runs amortise the fixed cost of a stretch as well as 1,000 do
#: (case 1: 2.74 M instructions a run in chunks of 100, 2.79 M in 250, 3.13 M in one chunk
#: of 1,000, against 3.32 M for the Trajectories of one batch of 1,000)
CHUNK_RUNS = 100
#: stretches per span, the span being the case's default t_end (or t_end if shorter): a long
#: t_end does not coarsen the grid of a short run; later stretches double with the run's
#: length (see Run.span).  Past a terminal event the integrator runs to the end of its
#: stretch harmlessly (x clamped to the rope).
_STRETCHES = 1


def _torque_schedule(torque) -> tuple[np.ndarray, np.ndarray]:
    """``torque = (t_breaks, values)`` checked, as two float arrays."""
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
@interrupts.surfaced
def simulate(case, params: Mapping[str, Any] | None = None, *, method: str | Method = "idas",
             t_end: float | None = None, rtol: float = 1e-10, atol: float = 1e-12,
             torque: tuple[Sequence[float], Sequence[float]] | None = None,
             n_points: int = 400, raise_on_failure: bool = True) -> Trajectory:
    """Simulate one case from its initial state until a terminal event or ``t_end``.

    ``case``: ``ex1`` .. ``ex4`` or an alias.  ``params`` maps parameter and option names
    (``winchocp cases`` lists them) to values; missing ones take the paper's data.
    ``method``: ``idas`` (the DAE, S algebraic) or ``cvodes`` (the ODE form), in any letter
    case, or a :class:`~winchocp.numerics.Method`.  ``rtol`` (1e-14 .. 1) and ``atol`` (m and
    m/s, 1e-30 .. 1): the integrator's relative and absolute tolerances.  ``t_end`` (s)
    defaults per case.  ``torque=(t_breaks, values)`` replaces the constant torque ``M`` by a
    piecewise-constant one (``values[i]`` on ``[t_breaks[i], t_breaks[i+1])``, the last value
    held; ``t_end`` then defaults to ``t_breaks[-1]``).  ``n_points``: output intervals per
    span of the case's default ``t_end`` (or of ``t_end`` if shorter); values below 200 give
    200 (events are detected on this grid; the points of a terminal event and of mode
    switches are added, recorded events are in ``events``).  An integrator failure raises
    :class:`~winchocp.errors.IntegrationError` carrying the partial trajectory
    (``raise_on_failure=False`` returns it with status ``failed``), as does a run that spends
    its work budget (:data:`MAX_STEPS` SUNDIALS steps, :data:`MAX_EVENTS` events,
    :data:`MAX_RUN_POINTS` output points; a request whose output grid alone exceeds the
    latter is refused).
    """
    raise_on_failure = checks.flag("raise_on_failure", raise_on_failure)
    traj = simulate_many(case, [{} if params is None else params], method=method, t_end=t_end, rtol=rtol,
                         atol=atol, torque=torque, n_points=n_points)[0]
    if traj.status == "failed" and raise_on_failure:
        raise IntegrationError(traj.message, traj.t_final, traj)
    return traj


@interrupts.surfaced
def simulate_many(case, param_sets: Sequence[Mapping[str, Any]], *, method: str | Method = "idas",
                  t_end: float | None = None, rtol: float = 1e-10, atol: float = 1e-12,
                  torque: tuple[Sequence[float], Sequence[float]] | None = None,
                  n_points: int = 400, workers: int | Callable = 1, keep: str = "trajectory",
                  progress: Callable[[int, int], Any] | None = None) -> list[Trajectory] | list[RunSummary]:
    """Simulate many parameter sets of one case at once; failures are returned as data.

    ``param_sets``: a sequence of ``params`` mappings (a bad entry is named by its index);
    ``method``, ``t_end``, ``rtol``, ``atol``, ``torque`` and ``n_points`` as in
    :func:`simulate`, the same for every run.  Runs that share an option set advance in
    lockstep, one mapped integrator call per stretch.  ``workers`` > 1 (or -1: every core)
    splits the batch over that many processes (at least 32 runs each; they stay alive for
    the next batch: :mod:`winchocp.simulation.parallel`); a map-like callable is used as
    ``workers(function, chunks)``.  Returns one :class:`Trajectory` per entry of
    ``param_sets``, in order; the trajectories do not depend on ``workers``, the solver
    statistics of a batch with failures may (a failed mapped call is redone run by run).

    ``keep="summary"`` (any letter case) returns a :class:`~winchocp.results.RunSummary`
    per run instead: the fields of its trajectory without the arrays (under 2 KB a run).
    The runs are then simulated in chunks of :data:`CHUNK_RUNS`, each reduced to its
    summaries before the next starts (on worker processes too, which send back summaries),
    so that memory does not grow with the batch.  A run's summary equals its trajectory's
    fields, except that in a batch of more than one chunk the work counters of ``stats``
    may differ, as they may with ``workers`` (steps are counted where a stretch is
    integrated alone, and a failed mapped call is counted and redone run by run).
    ``progress(done, total)`` (runs) is called after each chunk, or after the whole batch
    (after each worker's share) with ``keep="trajectory"``.
    """
    model = get_model(case)
    method = get_method(method)
    rtol = checks.number("rtol", rtol, RTOL_MIN, 1.0, high_open=True, allowed=f"a number with {RTOL_MIN:g} "
                         "<= rtol < 1", below="is below what double precision resolves")
    # IDAS does not return below atol ~1e-200 (case 1)
    atol = checks.number("atol", atol, ATOL_MIN, 1.0, high_open=True,
                         allowed=f"a number with {ATOL_MIN:g} <= atol < 1",
                         below="is below what the integrators resolve on these states (metres and m/s)")
    schedule = None if torque is None else _torque_schedule(torque)
    if t_end is None:
        t_end = model.t_end if schedule is None else float(schedule[0][-1])
    t_end = checks.number("t_end", t_end, 0.0, math.inf, low_open=True, high_open=True,
                          allowed="a finite number with t_end > 0 (s)")
    n_points = checks.integer("n_points", n_points, 2, MAX_POINTS)
    _check_run_points(model, t_end, schedule, n_points)
    summary = _keep(keep) == "summary"
    if progress is not None and not callable(progress):
        raise ParameterError("progress", f"{type(progress).__name__} is not callable",
                             "a callable progress(done, total) or None")
    param_sets, resolved = _resolved(model, param_sets)
    workers = worker_count(workers)
    if workers != 1:
        for key in {model.option_key(options) for _, options in resolved}:  # inherited by forked workers
            for n in (_grid_size(n_points), 1):
                integrator(model.dae(dict(key)), method, rtol, atol, n)
        if summary:
            job = functools.partial(_summary_chunk, case, schedule, t_end, method, rtol, atol, n_points)
            return parallel_map(job, param_sets, workers, size=CHUNK_RUNS, progress=progress)
        job = functools.partial(_serial_batch, case, method=method, t_end=t_end, rtol=rtol, atol=atol,
                                torque=torque, n_points=n_points)
        return parallel_map(job, param_sets, workers, unpack=unpack_trajectories, progress=progress)
    size = CHUNK_RUNS if summary else max(1, len(resolved))
    out: list = []
    for start in range(0, len(resolved), size):
        out += _simulated(model, resolved[start:start + size], schedule, t_end, method, rtol, atol, n_points,
                          summary)
        if progress is not None:
            progress(len(out), len(resolved))
    return out


def _keep(keep) -> str:
    """``keep`` checked: ``trajectory`` or ``summary`` (any letter case)."""
    name = keep.lower() if isinstance(keep, str) else None
    if name not in KEEP:
        raise ParameterError("keep", f"{checks.shown(keep)} is not a kind of result to keep",
                             " or ".join(f"'{k}'" for k in KEEP))
    return name


def _simulated(model, resolved: list, schedule, t_end: float, method: Method, rtol: float, atol: float,
               n_points: int, summary: bool) -> list[Trajectory] | list[RunSummary]:
    """The runs of ``resolved`` ((values, options) each) from start to end, those that share
    an option set in lockstep; one Trajectory (``summary``: RunSummary) per entry, in order."""
    runs, groups = [], {}
    for values, options in resolved:
        run = _start(model, values, options, schedule, t_end)
        runs.append(run)
        groups.setdefault(model.option_key(options), []).append(run)
    done = {}
    for key, members in groups.items():
        dae = model.dae(dict(key))
        _advance(model, dae, members, method, rtol, atol, n_points)
        done.update(zip(map(id, members), assemble(model, dae, members, method, rtol, atol, summary)))
    return [done[id(r)] for r in runs]


def _check_run_points(model, t_end: float, schedule, n_points: int) -> None:
    """Refuse a request whose output grid alone exceeds :data:`MAX_RUN_POINTS` points a run:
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


def _resolved(model, param_sets) -> tuple[list, list]:
    """``param_sets`` as a list, and each entry's (values, options); bad input raises here,
    naming the entry of a batch."""
    if isinstance(param_sets, (Mapping, str, bytes)) or not isinstance(param_sets, Iterable):
        raise ParameterError("param_sets", f"{type(param_sets).__name__} is not a sequence of parameter "
                             "mappings", "a list of mappings, e.g. [{'M': 50}, {'M': 60}]")
    param_sets = list(param_sets)  # read once (it may be an iterator)
    resolved = []
    for k, params in enumerate(param_sets):
        try:
            resolved.append(model.resolve(params))
        except ParameterError as err:
            if len(param_sets) == 1:
                raise
            raise ParameterError(err.name, f"{err.message} (param_sets[{k}])", err.allowed) from None
    return param_sets, resolved


def _start(model, values: dict, options: dict, schedule, t_end: float) -> Run:
    """A run at its initial state, in the mode it starts in, with its first output point."""
    dae = model.dae(options)
    x0 = np.array([values["x0"], values["v0"]])
    breaks, torques = schedule or (np.array([0.0, t_end]), np.array([values["M"]]))
    start = dict(values, M=float(torques[0]))  # the torque of the start, a schedule's first one
    upward = lambda: float(buffered(dae.acceleration_function)(0.0, x0, 0.0, model.p_vector(start, 1))[0][0, 0])  # noqa: E731
    mode = dae.initial_mode(values, x0[0], x0[1], upward)
    run = Run(values, options, breaks, torques, t_end, x0, mode, schedule=schedule is not None)
    run.keep(0.0, x0, 0.0, run.p(model))
    return run


def _serial_batch(case, param_sets, **settings) -> tuple:
    """One worker's share of a parallel :func:`simulate_many`, packed for the way back."""
    return pack_trajectories(simulate_many(case, param_sets, workers=1, **settings))


@interrupts.surfaced
def _summary_chunk(case, schedule, t_end: float, method: Method, rtol: float, atol: float, n_points: int,
                   param_sets: list) -> list[RunSummary]:
    """One chunk of a parallel ``keep="summary"`` batch (arguments checked by the caller),
    simulated in lockstep as in a serial batch: its summaries."""
    model = get_model(case)
    return _simulated(model, _resolved(model, param_sets)[1], schedule, t_end, method, rtol, atol, n_points, True)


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
def _advance(model, dae: DAE, runs: list[Run], method: Method, rtol: float, atol: float,
             n_points: int) -> None:
    """Advance the runs (of one option set) stretch by stretch, in lockstep, until each has
    ended: integrate, locate the events on the stretch, act on them, and end the runs that
    exceed their work budget.  A run that has lasted ``_LOCKSTEP_SPANS`` first stretches goes
    on alone once the others have ended or lasted as long."""
    stretch = min(runs[0].t_end, model.t_end) / _STRETCHES
    n = _grid_size(n_points)
    f_grid = integrator(dae, method, rtol, atol, n)
    f_step = integrator(dae, method, rtol, atol, 1)
    directions = np.array([e.direction for e in dae.events], dtype=float)
    terminal = np.array([e.action == "terminal" for e in dae.events])
    every = np.array([e.action == "continue" for e in dae.events])
    tau = _unit_grid(n)
    kept: dict = {}
    while True:
        act = [r for r in runs if r.status is None]
        if not act:
            return
        act = [r for r in act if r.t <= _LOCKSTEP_SPANS * stretch] or act[:1]
        st = _integrate(model, dae, act, method, f_grid, stretch, tau, directions)
        todo = _crossings_to_locate(dae, st, directions, terminal, every)
        requests, located = _locate_stops(model, dae, method, f_step, st, todo, n, rtol, atol, directions)
        by_run = _located_by_run(requests, located, st.errors)
        for i, r in enumerate(act):
            if st.errors[i] is not None:
                _failed_stretch(r, st.spans[i], method, st.errors[i])
            else:
                _finish_stretch(dae, r, i, st, by_run.get(i, ()))
        _spend_budget(act, n, kept, method)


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
                     f"budget of a run (winchocp.simulation.driver); {shorter} keeps within it")


def _integrate(model, dae: DAE, act: list[Run], method: Method, f_grid, stretch: float, tau: np.ndarray,
               directions: np.ndarray) -> Stretch:
    """The next stretch of every active run in one mapped call, with the event guards on
    its output grid."""
    n = tau.size - 1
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


def _locate_stops(model, dae: DAE, method: Method, f_step, st: Stretch, todo: dict, n: int, rtol: float,
                  atol: float, directions: np.ndarray) -> tuple[list, list]:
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
        found = _locate(dae, method, f_step, st, batch, directions)
        _drop_grazes(dae, st, batch, found, rtol, atol, model.t_end, directions)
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
    r.max_span = span / 8
    if r.max_span < 1e-9 * max(1.0, r.t_end):
        r.status = "failed"
        r.message = (f"{method.name.upper()} failed at t = {r.t:.10g} s (x = {r.x[0]:.6g} m, "
                     f"v = {r.x[1]:.6g} m/s): {' '.join(str(err).split())}")
