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
from ..checks import ATOL_MIN, RTOL_MIN
from ..errors import IntegrationError, ParameterError
from ..models import get_model
from ..numerics import Method, buffered, get_method
from ..results import RunSummary, Trajectory, pack_trajectories, unpack_trajectories
from .integrators import integrator
from .parallel import checked_executor, executor_map, failed_runs, parallel_map, worker_count
from .runs import Run, assemble
from .advance import MAX_POINTS, _advance, _check_run_points, _grid_size
from .engines import STACK_MIN, Lockstep, Stacked, get_engine
from .estimates import tighter, with_errors

#: what :func:`simulate_many` returns per run (``keep``)
KEEP = ("trajectory", "summary")
#: runs per chunk of a ``keep="summary"`` batch: each chunk is simulated (one full stack of
#: the stacked engine) and reduced to its summaries before the next starts.  While it
#: advances a chunk holds ~250 KB a run (case 1, n_points 400), ~64 MB in all
CHUNK_RUNS = 256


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
             n_points: int = 400, raise_on_failure: bool = True, error_estimate: bool = False) -> Trajectory:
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
    its work budget (:data:`~winchocp.simulation.advance.MAX_STEPS` SUNDIALS steps, :data:`~winchocp.simulation.advance.MAX_EVENTS` events,
    :data:`~winchocp.simulation.advance.MAX_RUN_POINTS` output points; a request whose output grid alone exceeds the
    latter is refused).  ``error_estimate=True`` runs the case a second time at tolerances
    100 times tighter and gives every event its ``t_error`` and the trajectory its
    ``t_final_error`` (s): the differences (:mod:`winchocp.simulation.estimates`).
    """
    raise_on_failure = checks.flag("raise_on_failure", raise_on_failure)
    traj = simulate_many(case, [{} if params is None else params], method=method, t_end=t_end, rtol=rtol,
                         atol=atol, torque=torque, n_points=n_points, error_estimate=error_estimate)[0]
    if traj.status == "failed" and raise_on_failure:
        raise IntegrationError(traj.message, traj.t_final, traj)
    return traj


@interrupts.surfaced
def simulate_many(case, param_sets: Sequence[Mapping[str, Any]], *, method: str | Method = "idas",
                  t_end: float | None = None, rtol: float = 1e-10, atol: float = 1e-12,
                  torque: tuple[Sequence[float], Sequence[float]] | None = None,
                  n_points: int = 400, workers: int | Callable = 1, keep: str = "trajectory",
                  progress: Callable[[int, int], Any] | None = None, executor: Any = None,
                  engine: str = "auto", error_estimate: bool = False) -> list[Trajectory] | list[RunSummary]:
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
    ``executor``: a :class:`concurrent.futures.Executor` (with ``workers=1``), e.g. a Dask
    cluster's (:func:`~winchocp.simulation.cluster_executor`), runs the chunks as tasks
    (:func:`~winchocp.simulation.parallel.executor_map`: results in order, ``progress`` as
    they arrive, the runs of a task that fails returned as failed, status ``failed``).
    ``engine``: ``stacked`` (up to 1,024 runs of an option set in one SUNDIALS system, each
    run output on ``n_points`` intervals up to its stop: :mod:`~winchocp.simulation.engines`),
    ``lockstep`` (each run on its own) or ``auto`` (stacked from 8 runs of an option set);
    ``error_estimate`` as in :func:`simulate`, for every run.
    """
    model = get_model(case)
    method = get_method(method)
    rtol, atol = _tolerances(rtol, atol)
    schedule = None if torque is None else _torque_schedule(torque)
    if t_end is None:
        t_end = model.t_end if schedule is None else float(schedule[0][-1])
    t_end = checks.number("t_end", t_end, 0.0, math.inf, low_open=True, high_open=True,
                          allowed="a finite number with t_end > 0 (s)")
    n_points = checks.integer("n_points", n_points, 2, MAX_POINTS)
    _check_run_points(model, t_end, schedule, n_points)
    summary = _keep(keep) == "summary"
    engine = get_engine(engine)
    _check_progress(progress)
    param_sets, resolved = _resolved(model, param_sets)
    if checks.flag("error_estimate", error_estimate):
        again = functools.partial(simulate_many, case, param_sets, method=method, t_end=t_end, torque=torque,
                                  n_points=n_points, workers=workers, keep=keep, executor=executor, engine=engine)
        tight = dict(zip(("rtol", "atol"), tighter(rtol, atol)))
        return with_errors(again(rtol=rtol, atol=atol, progress=progress), again(**tight))
    executor = checked_executor(executor, workers)
    workers = worker_count(workers)
    if workers != 1:
        for key in {model.option_key(options) for _, options in resolved}:  # inherited by forked workers
            for n in (_grid_size(n_points), 1):
                integrator(model.dae(dict(key)), method, rtol, atol, n)
    if workers != 1 or executor is not None:
        job = (functools.partial(_summary_chunk, case, schedule, t_end, method, rtol, atol, n_points, engine)
               if summary else functools.partial(_serial_batch, case, method=method, t_end=t_end, rtol=rtol,
                                                 atol=atol, torque=torque, n_points=n_points, engine=engine))
        size, unpack = (CHUNK_RUNS, list) if summary else (None, unpack_trajectories)
        if executor is None:
            return parallel_map(job, param_sets, workers, unpack=unpack, size=size, progress=progress)
        begin = functools.partial(_start, model, schedule=schedule, t_end=t_end)
        lost = functools.partial(failed_runs, model, begin, resolved, method, rtol, atol, summary)
        return executor_map(executor, job, param_sets, size, unpack, lost, progress)
    size = CHUNK_RUNS if summary else max(1, len(resolved))
    out: list = []
    for start in range(0, len(resolved), size):
        out += _simulated(model, resolved[start:start + size], schedule, t_end, method, rtol, atol, n_points,
                          summary, engine)
        if progress is not None:
            progress(len(out), len(resolved))
    return out


def _tolerances(rtol, atol) -> tuple[float, float]:
    """``rtol`` and ``atol`` checked."""
    rtol = checks.number("rtol", rtol, RTOL_MIN, 1.0, high_open=True, allowed=f"a number with {RTOL_MIN:g} "
                         "<= rtol < 1", below="is below what double precision resolves")
    # IDAS does not return below atol ~1e-200 (case 1)
    atol = checks.number("atol", atol, ATOL_MIN, 1.0, high_open=True,
                         allowed=f"a number with {ATOL_MIN:g} <= atol < 1",
                         below="is below what the integrators resolve on these states (metres and m/s)")
    return rtol, atol


def _check_progress(progress) -> None:
    if progress is not None and not callable(progress):
        raise ParameterError("progress", f"{type(progress).__name__} is not callable",
                             "a callable progress(done, total) or None")


def _keep(keep) -> str:
    """``keep`` checked: ``trajectory`` or ``summary`` (any letter case)."""
    name = keep.lower() if isinstance(keep, str) else None
    if name not in KEEP:
        raise ParameterError("keep", f"{checks.shown(keep)} is not a kind of result to keep",
                             " or ".join(f"'{k}'" for k in KEEP))
    return name


def _simulated(model, resolved: list, schedule, t_end: float, method: Method, rtol: float, atol: float,
               n_points: int, summary: bool, engine: str = "auto") -> list[Trajectory] | list[RunSummary]:
    """The runs of ``resolved`` ((values, options) each) from start to end, those that share
    an option set together (stacked or in lockstep: ``engine``); one Trajectory
    (``summary``: RunSummary) per entry, in order."""
    runs, groups = [], {}
    for values, options in resolved:
        run = _start(model, values, options, schedule, t_end)
        runs.append(run)
        groups.setdefault(model.option_key(options), []).append(run)
    done = {}
    for key, members in groups.items():
        dae = model.dae(dict(key))
        stack = engine == "stacked" or (engine == "auto" and len(members) >= STACK_MIN)
        _advance(model, dae, members, (Stacked if stack else Lockstep)(dae, method, rtol, atol), n_points)
        done.update(zip(map(id, members), assemble(model, dae, members, method, rtol, atol, summary)))
    return [done[id(r)] for r in runs]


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
                   engine: str, param_sets: list) -> list[RunSummary]:
    """One chunk of a parallel ``keep="summary"`` batch (arguments checked by the caller),
    simulated in lockstep as in a serial batch: its summaries."""
    model = get_model(case)
    return _simulated(model, _resolved(model, param_sets)[1], schedule, t_end, method, rtol, atol, n_points, True,
                      engine)
