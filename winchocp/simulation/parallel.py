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
"""
from __future__ import annotations

import atexit
import itertools
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Sequence

from ..checks import integer
from ..errors import ParameterError

#: a worker process is worth its start-up cost only with at least this many runs
MIN_RUNS_PER_WORKER = 32
_POOLS: dict[int, ProcessPoolExecutor] = {}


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
