"""Batches of independent runs on several processes.

CasADi's own parallel map (``Function.map(n, "thread")``) was measured no faster than its
serial map on this package's integrators, and the CasADi Python bindings keep the GIL, so
threads cannot help either.  A batch is therefore split into contiguous chunks, one per
worker process, or into chunks of a fixed size handed out to the workers in turn (the
chunks of ``simulate_many(..., keep="summary")``, whose results arrive chunk by chunk).
On POSIX the workers are forked: they inherit the integrators already built by the parent
(copy-on-write), so a worker starts in milliseconds.  Elsewhere they are spawned and build
their own.  The workers of a given count stay alive for the next batch
(and are shut down at exit).

``workers`` follows scipy's convention (``scipy.optimize.differential_evolution``): an int
(``-1``: every core), or a map-like callable used as ``workers(function, chunks)``.

``simulate_many(..., executor=...)`` hands the chunks to any
:class:`concurrent.futures.Executor` instead (:func:`executor_map`): a
``ProcessPoolExecutor``, or a Dask cluster's (:func:`cluster_executor`).  A chunk whose task
raises (its worker killed, the task cancelled, any error on the way) comes back as failed
runs (:func:`failed_runs`), so that a batch always returns one result per run.
"""
from __future__ import annotations

import atexit
import concurrent.futures as cf
import contextlib
import gc
import itertools
import multiprocessing
import os
import queue
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Iterator, Sequence

from ..checks import as_float, integer, number, shown
from ..errors import ParameterError
from ..numerics import Method
from .engines import MAX_STACK
from .runs import Run, assemble

#: a worker process is worth its start-up cost only with at least this many runs
MIN_RUNS_PER_WORKER = 32
_POOLS: dict[int, ProcessPoolExecutor] = {}
#: runs per task of a ``keep="trajectory"`` batch on an executor (``keep="summary"``: the
#: driver's ``CHUNK_RUNS``): one full stack of the stacked engine, long beside a Dask task's
#: overhead (~1 ms); the task sends back about 20 MB (case 1)
EXECUTOR_RUNS = MAX_STACK
#: seconds :func:`cluster_executor` waits for the scheduler to answer
CONNECT_TIMEOUT = 5.0
_POLL = 1.0  # seconds of a wait for the next task to complete (then the wait goes on)
_EXECUTOR_ALLOWED = "a concurrent.futures.Executor (a ProcessPoolExecutor, a Dask client's get_executor()) or None"


def worker_count(workers: Any) -> int | Callable:
    """``workers`` checked: an int >= 1, -1 for every core, or a map-like callable."""
    if callable(workers):
        return workers
    cores = os.cpu_count() or 1
    most = 4 * cores  # more processes than that only add forking and memory
    allowed = f"an integer in [1, {most}] (4 per core), -1 (every core) or a map-like callable"
    count = integer("workers", workers, -1, most, allowed=allowed)
    if count == 0:
        raise ParameterError("workers", "0 is not a worker count", allowed)
    return cores if count == -1 else count


def chunks(items: Sequence, count: int) -> list[list]:
    """``items`` in ``count`` contiguous chunks of nearly equal size (order kept)."""
    size, extra = divmod(len(items), count)
    out, start = [], 0
    for k in range(count):
        stop = start + size + (k < extra)
        out.append(list(items[start:stop]))
        start = stop
    return out


def parallel_map(function: Callable, items: Sequence, workers: int | Callable, unpack: Callable = list,
                 size: int | None = None, progress: Callable[[int, int], Any] | None = None) -> list:
    """``function`` on chunks of ``items`` on ``workers`` processes, results flattened.

    ``function`` takes a list of items and returns its results for them in a form that
    ``unpack`` turns into a list of the same length (a compact form travels back from a
    worker faster); it must pickle (a module-level function or a ``functools.partial`` of
    one).  The chunks: one per process, each of at least :data:`MIN_RUNS_PER_WORKER`
    items; with ``size``, contiguous chunks of ``size`` items (the last one shorter), handed
    out to the processes in turn.  A callable ``workers`` is handed the chunks (one per core
    at most without ``size``); with an int, few items or one worker, everything runs here,
    chunk by chunk.  ``progress(done, total)`` (items) is called as each chunk's results
    arrive, in order.
    """
    processes = (os.cpu_count() or 1) if callable(workers) else workers
    count = min(processes, len(items) // MIN_RUNS_PER_WORKER)
    if size is None:
        pieces = chunks(items, max(1, count))
    else:
        pieces = [list(items[k:k + size]) for k in range(0, len(items), size)]
    out: list = []
    if callable(workers):
        return _gather(workers(function, pieces), unpack, progress, len(items), out)
    if count <= 1:
        return _gather(map(function, pieces), unpack, progress, len(items), out)
    try:
        return _gather(_pool(count).map(function, pieces), unpack, progress, len(items), out)
    except BrokenProcessPool:  # a worker died (killed, out of memory): the rest once more, new workers
        _POOLS.pop(count).shutdown(wait=False)
        rest = [piece for piece, end in zip(pieces, itertools.accumulate(map(len, pieces))) if end > len(out)]
        return _gather(_pool(count).map(function, rest), unpack, progress, len(items), out)


def _gather(parts, unpack: Callable, progress, total: int, out: list) -> list:
    """The results of the chunks ``parts`` (an iterable, in order) appended to ``out``, with
    ``progress`` after each."""
    for part in parts:
        out += unpack(part)
        if progress is not None:
            progress(len(out), total)
    return out


def _pool(count: int) -> ProcessPoolExecutor:
    """The worker processes of this size, started once and reused: their start-up (and, when
    forked, the copy-on-write faults of their first run) is paid by the first batch only.
    Workers forked later than a cache entry of the parent build that entry themselves."""
    if count not in _POOLS:
        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("fork" if "fork" in methods else None)
        _POOLS[count] = ProcessPoolExecutor(max_workers=count, mp_context=context)
    return _POOLS[count]


@atexit.register
def _shutdown() -> None:
    for pool in _POOLS.values():
        pool.shutdown(wait=False, cancel_futures=True)
    _POOLS.clear()


# -- executors ------------------------------------------------------------------------------
def checked_executor(executor: Any, workers: Any) -> cf.Executor | None:
    """``executor`` checked: None, or an object with a ``submit`` method (an instance, not a
    class), given with ``workers`` = 1 only."""
    if executor is None:
        return None
    if isinstance(executor, type) or not callable(getattr(executor, "submit", None)):
        what = f"the class {executor.__name__}, not an instance" if isinstance(executor, type) else (
            f"{shown(executor)} has no submit method")
        raise ParameterError("executor", f"{what}: not an executor", _EXECUTOR_ALLOWED)
    if callable(workers) or as_float(workers) != 1:
        raise ParameterError("executor", f"given with workers={shown(workers)}: the executor's workers run the "
                             "batch", "an executor with workers=1 (the default), or workers without an executor")
    return executor


def executor_map(executor: cf.Executor, function: Callable, items: Sequence, size: int | None,
                 unpack: Callable, failed: Callable[[int, int, str], list],
                 progress: Callable[[int, int], Any] | None = None) -> list:
    """``function`` on contiguous chunks of ``size`` items (None: :data:`EXECUTOR_RUNS`),
    one task each on ``executor``; the results, ``unpack``-ed, in the order of ``items``.

    Every chunk is submitted at once and collected as it completes (or is cancelled), with
    ``progress(done, total)`` (items) after each.  A chunk whose task raises an
    :class:`Exception` (``BrokenProcessPool``, Dask's ``KilledWorker``, a cancelled
    future, an error of the task or of its pickling), or returns the wrong number of
    results, is replaced by ``failed(start, stop, message)``: one result per item of
    ``items[start:stop]``, the message naming the error and the chunk.  Anything else (a
    ``KeyboardInterrupt`` here, an error of ``progress``) cancels the futures still
    pending and propagates; tasks already running finish on their workers.
    """
    size = EXECUTOR_RUNS if size is None else size
    bounds = [(lo, min(lo + size, len(items))) for lo in range(0, len(items), size)]
    parts: list = [None] * len(bounds)
    futures: dict = {}
    arrivals: queue.SimpleQueue = queue.SimpleQueue()  # futures as they complete
    done = [0]  # items whose results have arrived

    def arrived(k: int, part: list) -> None:
        parts[k] = part
        done[0] += len(part)
        if progress is not None:
            progress(done[0], len(items))

    try:
        for k, (lo, hi) in enumerate(bounds):
            try:
                future = executor.submit(function, list(items[lo:hi]))
            except Exception as err:  # a broken or closed executor: this chunk is lost
                arrived(k, failed(lo, hi, _lost(k, bounds, err, "could not be submitted")))
                continue
            if not isinstance(future, cf.Future):
                raise ParameterError("executor", f"{type(executor).__name__}.submit returned "
                                     f"{type(future).__name__}, not a concurrent.futures.Future", _EXECUTOR_ALLOWED)
            futures[future] = k
            # a done callback, not cf.wait: it runs on cancel() too (an executor shut down
            # with cancel_futures notifies no waiter), and it is set once per future
            future.add_done_callback(arrivals.put)
        while futures:
            try:
                future = arrivals.get(timeout=_POLL)
            except queue.Empty:
                continue
            if future in futures:
                k = futures.pop(future)
                arrived(k, _collected(future, k, bounds, unpack, failed))
    except BaseException:
        for future in futures:
            future.cancel()
        raise
    return [result for part in parts for result in part]


def _collected(future: cf.Future, k: int, bounds: list, unpack: Callable, failed: Callable) -> list:
    """The results of chunk ``k`` from its completed ``future``, or its runs as failed."""
    lo, hi = bounds[k]
    try:
        part = unpack(future.result())
    except Exception as err:
        return failed(lo, hi, _lost(k, bounds, err, "lost"))
    if len(part) != hi - lo:
        return failed(lo, hi, _lost(k, bounds, None, f"returned {len(part)} results for {hi - lo} runs"))
    return part


def _lost(k: int, bounds: list, err: BaseException | None, what: str) -> str:
    """The message of the runs of chunk ``k`` that the executor did not simulate."""
    lo, hi = bounds[k]
    text = "" if err is None else ": " + type(err).__name__ + (": " if str(err) else "") + " ".join(str(err).split())
    return f"not simulated: chunk {k + 1} of {len(bounds)} (runs {lo} to {hi - 1}) {what} on the executor{text}"


def failed_runs(model, start: Callable[[dict, dict], Run], resolved: list, method: Method, rtol: float,
                atol: float, summary: bool, lo: int, hi: int, message: str) -> list:
    """The runs ``resolved[lo:hi]`` (``(values, options)`` each) ended as failed with
    ``message`` at their initial state (``start(values, options)``, the driver's start of
    a run): a Trajectory of the initial point each (``summary``: a RunSummary), built as
    the driver builds them."""
    out = []
    for values, options in resolved[lo:hi]:
        run = start(values, options)
        run.status, run.message = "failed", message
        out += assemble(model, model.dae(options), [run], method, rtol, atol, summary)
    return out


@contextlib.contextmanager
def cluster_executor(address: str, timeout: float = CONNECT_TIMEOUT) -> Iterator[cf.Executor]:
    """A Dask cluster's executor, for ``simulate_many(..., executor=...)``.

    Connects a ``distributed.Client`` to the scheduler at ``address`` (e.g.
    ``"tcp://host:8786"``, as ``dask scheduler`` prints it), waiting at most ``timeout``
    seconds (0.1 .. 600), and yields the client's executor; both are closed when the block
    ends.  Each task runs as its own Dask task (``pure=False``).  The workers need winchocp
    installed, in the same version.  Without the ``distributed`` package (``pip install
    "winchocp[distributed]"``), a bad address or no scheduler answering there raises
    :class:`~winchocp.errors.ParameterError` naming ``scheduler``.
    """
    allowed = 'the address of a Dask scheduler, e.g. "tcp://host:8786"'
    try:
        import distributed
    except ImportError:
        raise ParameterError("scheduler", "a Dask cluster needs the distributed package, which is not installed",
                             'pip install "winchocp[distributed]"') from None
    if not isinstance(address, str) or not address.strip():
        raise ParameterError("scheduler", f"{shown(address)} is not a scheduler address", allowed)
    timeout = number("timeout", timeout, 0.1, 600.0, allowed="a number of seconds in [0.1, 600]")
    why = None
    try:
        client = distributed.Client(address, timeout=timeout, set_as_default=False)
    except (OSError, ValueError, TypeError) as err:  # nothing answering; a malformed address
        why = " ".join(str(err).split())
    if why is not None:
        gc.collect()  # the half-made client closes its connections now, not at exit
        raise ParameterError("scheduler", f"no Dask scheduler reached at {address!r}: {why}", allowed)
    executor = client.get_executor(pure=False)
    try:
        yield executor
    finally:
        executor.shutdown(wait=False)
        client.close()
