"""simulate_many(..., executor=...): a batch on a ``concurrent.futures.Executor``.

The reference of every batch here is the same batch simulated locally (no executor), whose
own correctness the other test files check against independent references.  An executor
runs the local computation on each chunk (the chunks of ``keep="summary"`` are the local
ones; a ``keep="trajectory"`` task simulates its chunk as a local batch of that chunk), so
its results must be identical to the local ones, field by field and bit for bit, solver
counters included.  A task that fails (its worker killed, the task cancelled, an error)
must give exactly its chunk's runs as failed results, the others unchanged, none missing.

Executors: a synchronous one written here (failures injected without processes),
``ProcessPoolExecutor`` (forked), and a ``distributed.LocalCluster`` on 127.0.0.1 (two
worker processes), started once for the module and used by the last tests only, so that
no process is forked while its threads run.  Every batch on an executor runs under
:func:`deadline`: a hang fails the test instead of stopping the suite.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import multiprocessing
import os
import signal
import socket
import sys
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

from test_summary import SETS, identical
from winchocp import ParameterError, simulate_many
from winchocp.results import RunSummary, Trajectory
from winchocp.simulation import cluster_executor, driver, parallel

FORK = multiprocessing.get_context("fork")
#: the batch of the small tests: case 1 at random torques and drum masses, with runs that
#: fail (M = 1e300), end at the start and use another option set
rng = np.random.default_rng(15)
SMALL = SETS["ex1"] + [{"M": float(M), "Mb": float(mb)} for M, mb in zip(rng.uniform(45, 80, 52),
                                                                         rng.uniform(5, 20, 52))]
CHUNK = 10  # runs per task in the small tests (CHUNK_RUNS and EXECUTOR_RUNS set to it)


@contextlib.contextmanager
def deadline(seconds: float):
    """Raise TimeoutError in this (the main) thread if the block lasts ``seconds``."""
    def expire(signum, frame):
        raise TimeoutError(f"the batch did not return within {seconds} s")
    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture
def chunks(monkeypatch):
    """Tasks of CHUNK runs for one test, with either ``keep``."""
    monkeypatch.setattr(driver, "CHUNK_RUNS", CHUNK)
    monkeypatch.setattr(parallel, "EXECUTOR_RUNS", CHUNK)


def same(a, b, where: str = "") -> None:
    """:func:`identical`, with arrays (of trajectories) compared bit for bit."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert isinstance(a, np.ndarray) and isinstance(b, np.ndarray), where
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), where
    elif isinstance(a, list):
        assert type(b) is list and len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{where}[{k}]")
    elif isinstance(a, Trajectory):
        assert type(b) is Trajectory, where
        for f in dataclasses.fields(a):
            same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, Mapping) and any(isinstance(v, np.ndarray) for v in a.values()):
        assert isinstance(b, Mapping) and list(a) == list(b), where
        for k in a:
            same(a[k], b[k], f"{where}.{k}")
    else:
        identical(a, b, where)


def local_by_chunk(sets: list, size: int, **kwargs) -> list:
    """The local trajectories of ``sets``, each chunk of ``size`` runs a batch of its own:
    the computation of a ``keep="trajectory"`` task."""
    return [tr for k in range(0, len(sets), size) for tr in simulate_many("ex1", sets[k:k + size], **kwargs)]


def assert_lost(result, local, chunk: int, n_chunks: int, error: str) -> None:
    """``result`` is the failed result of ``local``'s run in lost chunk ``chunk`` (0-based):
    the run's parameters at its initial state, status ``failed``, the message naming the
    chunk and the executor's error."""
    assert result.status == "failed" and not result.success and result.events == ()
    lo = chunk * CHUNK
    assert f"chunk {chunk + 1} of {n_chunks} (runs {lo} to {min(lo + CHUNK, len(SMALL)) - 1})" in result.message
    assert error in result.message and "\n" not in result.message
    identical(result.params, local.params)
    identical(result.options, local.options)
    assert result.case == local.case and result.method == local.method and result.rtol == local.rtol
    assert result.stats.steps == 0 and result.stats.integrator_calls == 0
    start = simulate_many(local.case, [{**local.params, **local.options}], method=local.method)[0]
    first = {k: float(getattr(start, k)[0]) for k in ("x", "v", "S", "omega", "r")}
    assert first["x"] == local.params["x0"] and first["v"] == local.params["v0"]
    if isinstance(result, RunSummary):
        assert result.t_final == 0.0 and list(result.final) == list(first)
        np.testing.assert_allclose(list(result.final.values()), list(first.values()), rtol=1e-13, atol=0)
        return
    assert isinstance(result, Trajectory) and result.t.tolist() == [0.0] and result.mode.tolist() == [start.mode[0]]
    np.testing.assert_allclose([float(getattr(result, k)[0]) for k in first], list(first.values()), rtol=1e-13,
                               atol=0)
    assert list(result.extra) == list(start.extra)


def check_batch(out: list, local: list, lost: dict) -> None:
    """One result per run, in order: the runs of the ``lost`` chunks failed (``lost`` maps
    each to the error its message names), every other run identical to the local one."""
    assert len(out) == len(local)
    n_chunks = -(-len(local) // CHUNK)
    for j, (mine, ref) in enumerate(zip(out, local)):
        if j // CHUNK in lost:
            assert_lost(mine, ref, j // CHUNK, n_chunks, lost[j // CHUNK])
        else:
            same(mine, ref, f"[{j}]")


class Inline(cf.Executor):
    """Runs each task at once, here; ``faults`` maps a task's index (submission order, the
    chunk's) to what happens instead: an exception raised by the task, ``"cancel"``
    (cancelled, no waiter notified), ``"submit"`` (``submit`` raises), ``"short"`` (a
    result short of one run), ``"no future"`` (``submit`` returns something else)."""

    def __init__(self, faults: dict | None = None):
        self.faults, self.submitted = faults or {}, []

    def submit(self, fn, /, *args, **kwargs):
        fault = self.faults.get(len(self.submitted))
        self.submitted.append(args)
        if fault == "submit":
            raise RuntimeError("cannot schedule new futures after shutdown")
        if fault == "no future":
            return fn(*args, **kwargs)
        future = cf.Future()
        if fault == "cancel":
            future.cancel()
        elif isinstance(fault, BaseException):
            future.set_exception(fault)
        else:  # "short": the results of the chunk without its last run
            future.set_result(fn(args[0][:-1] if fault == "short" else args[0], **kwargs))
        return future


class Killing(cf.Executor):
    """Hands every task to ``inner`` but task ``victim``, which is replaced by one that kills
    its own worker process (SIGKILL); ``futures`` by task (None: ``submit`` raised)."""

    def __init__(self, inner: cf.Executor, victim: int):
        self.inner, self.victim, self.futures = inner, victim, []

    def submit(self, fn, /, *args, **kwargs):
        k = len(self.futures)
        self.futures.append(None)
        task = (signal.raise_signal, signal.SIGKILL) if k == self.victim else (fn, *args)
        self.futures[k] = self.inner.submit(*task, **kwargs)
        return self.futures[k]

    def lost(self) -> set:
        """The tasks whose future raised (all are done once the batch has returned)."""
        return {k for k, f in enumerate(self.futures) if f is None or f.exception(timeout=0) is not None}


class OneProcessPerTask(cf.Executor):
    """Every task in a process of its own (forked): a killed worker loses its task only."""

    def __init__(self):
        self.pools = []

    def submit(self, fn, /, *args, **kwargs):
        self.pools.append(ProcessPoolExecutor(1, mp_context=FORK))
        return self.pools[-1].submit(fn, *args, **kwargs)

    def shutdown(self, wait=True, *, cancel_futures=False):
        for pool in self.pools:
            pool.shutdown(wait=wait, cancel_futures=cancel_futures)


# -- bad input ------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", ["ProcessPoolExecutor", object(), 4, ProcessPoolExecutor, map, [Inline()]])
def test_what_is_not_an_executor_is_refused_by_name(bad):
    with pytest.raises(ParameterError) as info:
        simulate_many("ex1", [{}], executor=bad)
    assert info.value.name == "executor" and "concurrent.futures.Executor" in info.value.allowed


@pytest.mark.parametrize("workers", [2, -1, map, 0, True, 1.5])
def test_an_executor_with_workers_is_refused_before_any_run(workers):
    executor = Inline()
    with pytest.raises(ParameterError) as info:
        simulate_many("ex1", [{}, {}], executor=executor, workers=workers)
    assert info.value.name == "executor" and "workers" in str(info.value) and executor.submitted == []


def test_a_submit_that_returns_no_future_is_refused_by_name(chunks):
    with pytest.raises(ParameterError) as info:
        simulate_many("ex1", SMALL[:20], method="cvodes", executor=Inline({0: "no future"}))
    assert info.value.name == "executor" and "not a concurrent.futures.Future" in str(info.value)


def test_bad_input_is_refused_before_any_task():
    executor = Inline()
    for kwargs in (dict(keep="all"), dict(rtol=0.0), dict(progress=1)):
        with pytest.raises(ParameterError):
            simulate_many("ex1", [{}], executor=executor, **kwargs)
    with pytest.raises(ParameterError) as info:
        simulate_many("ex1", [{}, {"M": "x"}], executor=executor)
    assert info.value.name == "M" and "param_sets[1]" in str(info.value) and executor.submitted == []


# -- failures, order, progress (no processes) -----------------------------------------------
@pytest.mark.parametrize("keep", ["summary", "trajectory"])
def test_failed_tasks_give_failed_runs_for_their_chunk_only(chunks, keep):
    """Five kinds of lost task in one batch: each gives its chunk's runs as failed results
    (built as the driver builds a run's start), named by chunk and error; the other chunks
    are the local results, in order; progress counts every chunk once."""
    faults = {0: RuntimeError("boom\non two lines"), 2: "cancel", 3: "submit", 5: "short"}
    calls = []
    with deadline(60):
        out = simulate_many("ex1", SMALL, method="cvodes", keep=keep, executor=Inline(faults),
                            progress=lambda *a: calls.append(a))
    local = (simulate_many("ex1", SMALL, method="cvodes", keep="summary") if keep == "summary"
             else local_by_chunk(SMALL, CHUNK, method="cvodes"))
    check_batch(out, local, {0: "lost on the executor: RuntimeError: boom on two lines",
                             2: "lost on the executor: CancelledError",
                             3: "could not be submitted on the executor: RuntimeError: cannot schedule",
                             5: "returned 9 results for 10 runs on the executor"})
    assert sorted(done for done, _ in calls) == [10, 20, 30, 40, 50, 60] and {t for _, t in calls} == {60}


def test_an_empty_batch_submits_nothing():
    executor, calls = Inline(), []
    for keep in ("summary", "trajectory"):
        assert simulate_many("ex1", [], keep=keep, executor=executor, progress=lambda *a: calls.append(a)) == []
    assert executor.submitted == [] and calls == []


def test_an_interrupt_cancels_the_pending_tasks(chunks):
    """SIGINT while the batch waits (sent when the first task completes): KeyboardInterrupt
    reaches the caller, and the tasks not yet started are cancelled."""
    class Interrupting(cf.Executor):
        def __init__(self, inner):
            self.inner, self.futures = inner, []

        def submit(self, fn, /, *args, **kwargs):
            future = self.inner.submit(fn, *args, **kwargs)
            if not self.futures:
                future.add_done_callback(lambda f: os.kill(os.getpid(), signal.SIGINT))
            self.futures.append(future)
            return future

    with ThreadPoolExecutor(1) as pool:
        executor = Interrupting(pool)
        with deadline(60), pytest.raises(KeyboardInterrupt):
            simulate_many("ex1", SMALL, method="cvodes", keep="summary", executor=executor)
        # the first task done, the last one cancelled: the tasks not started then
        cancelled = [f.cancelled() for f in executor.futures]
        assert len(cancelled) == 6 and cancelled == sorted(cancelled) and cancelled[-1] and not cancelled[0]


# -- processes ------------------------------------------------------------------------------
def test_a_process_pool_gives_the_local_results(chunks):
    """Summaries and trajectories (IDAS and CVODES) through two forked processes: the local
    ones, bit for bit; progress as tasks complete."""
    with ProcessPoolExecutor(2, mp_context=FORK) as pool, deadline(120):
        calls = []
        summaries = simulate_many("ex1", SMALL, method="cvodes", keep="summary", executor=pool,
                                  progress=lambda *a: calls.append(a))
        trajectories = simulate_many("ex1", SMALL[:25], executor=pool)
    same(summaries, simulate_many("ex1", SMALL, method="cvodes", keep="summary"))
    same(trajectories, local_by_chunk(SMALL[:25], CHUNK))
    assert [done for done, _ in calls] == [10, 20, 30, 40, 50, 60]
    assert {tr.status for tr in trajectories} >= {"failed", "fully_wound", "rope_unwound"}


@pytest.mark.parametrize("keep", ["summary", "trajectory"])
def test_a_worker_killed_loses_its_chunk_only(chunks, keep):
    """Task 2 kills its process (SIGKILL) while the other tasks run in processes of their
    own: exactly chunk 2 comes back failed (BrokenProcessPool), every other run as locally."""
    executor = Killing(OneProcessPerTask(), victim=2)
    try:
        with deadline(120):
            out = simulate_many("ex1", SMALL, method="cvodes", keep=keep, executor=executor)
    finally:
        executor.inner.shutdown()
    local = (simulate_many("ex1", SMALL, method="cvodes", keep="summary") if keep == "summary"
             else local_by_chunk(SMALL, CHUNK, method="cvodes"))
    assert executor.lost() == {2}
    check_batch(out, local, {2: "BrokenProcessPool: A process in the process pool was terminated abruptly"})


def test_a_worker_killed_in_a_shared_pool(chunks):
    """In one pool of two processes a killed worker breaks the pool: the chunks not done
    then are lost (BrokenProcessPool, also at submission), the others are the local
    results; nothing is missing.  The victim's process took it after finishing another
    task, whose result was on its way, so at least one chunk arrives."""
    with ProcessPoolExecutor(2, mp_context=FORK) as pool:
        executor = Killing(pool, victim=2)
        with deadline(120):
            out = simulate_many("ex1", SMALL, method="cvodes", keep="summary", executor=executor)
    lost = executor.lost()
    assert 2 in lost and len(lost) < 6
    check_batch(out, simulate_many("ex1", SMALL, method="cvodes", keep="summary"),
                dict.fromkeys(lost, "BrokenProcessPool"))


# -- a Dask cluster -------------------------------------------------------------------------
def test_cluster_executor_without_distributed(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # `import distributed` raises ImportError
    with pytest.raises(ParameterError) as info:
        with cluster_executor("tcp://127.0.0.1:8786"):
            pass
    assert info.value.name == "scheduler" and 'pip install "winchocp[distributed]"' in str(info.value)


def test_cluster_executor_with_no_scheduler_there():
    """A port nothing listens on (bound, then released), a malformed address, a bad
    timeout: one-line errors naming ``scheduler`` (``timeout``) and the address."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    for where, timeout in [(address, 0.5), ("tcp://127.0.0.1", 0.5), ("bogus://127.0.0.1:1", 0.5), ("", 0.5)]:
        with deadline(20), pytest.raises(ParameterError) as info:
            with cluster_executor(where, timeout=timeout):
                pass
        assert info.value.name == "scheduler" and "\n" not in str(info.value), where
        assert repr(where) in str(info.value)
    with pytest.raises(ParameterError) as info:
        with cluster_executor(address, timeout=0):
            pass
    assert info.value.name == "timeout"


@pytest.fixture(scope="module")
def cluster():
    """Two worker processes (one thread each) on 127.0.0.1; a task whose worker dies is
    not retried (``allowed_failures=0``: it fails with KilledWorker at once)."""
    import distributed

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1", scheduler_kwargs={"allowed_failures": 0}) as local:
        yield local


def test_a_local_cluster_gives_the_local_results(cluster):
    """10,000 runs of case 1 (M in [45, 80] N m, Mb in [5, 20] kg), keep="summary", through
    cluster_executor: the local summaries, bit for bit, in order."""
    gen = np.random.default_rng(10_000)
    sets = [{"M": float(M), "Mb": float(mb)} for M, mb in zip(gen.uniform(45, 80, 10_000), gen.uniform(5, 20, 10_000))]
    calls = []
    with cluster_executor(cluster.scheduler_address) as executor, deadline(300):
        out = simulate_many("ex1", sets, method="cvodes", keep="summary", executor=executor,
                            progress=lambda *a: calls.append(a))
    same(out, simulate_many("ex1", sets, method="cvodes", keep="summary"))
    done = [d for d, _ in calls]
    assert len(calls) == -(-10_000 // driver.CHUNK_RUNS) and done == sorted(done) and calls[-1] == (10_000, 10_000)
    assert {s.status for s in out} == {"fully_wound", "rope_unwound"}


def test_a_local_cluster_gives_the_local_trajectories(cluster, chunks):
    with cluster_executor(cluster.scheduler_address) as executor, deadline(120):
        out = simulate_many("ex1", SMALL[:25], method="idas", executor=executor)
    same(out, local_by_chunk(SMALL[:25], CHUNK, method="idas"))


def test_a_cluster_worker_killed_loses_its_chunks(cluster, chunks):
    """Task 2 kills its Dask worker: the tasks the scheduler had on that worker fail with
    KilledWorker and their runs come back failed; every other run is the local one."""
    with cluster_executor(cluster.scheduler_address) as inner, deadline(120):
        executor = Killing(inner, victim=2)
        out = simulate_many("ex1", SMALL, method="cvodes", keep="summary", executor=executor)
    lost = executor.lost()
    assert 2 in lost and len(lost) < 6
    check_batch(out, simulate_many("ex1", SMALL, method="cvodes", keep="summary"), dict.fromkeys(lost, "KilledWorker"))
