"""Built objects are cached safely: bounded caches, no stale integrator for a reused id(),
stderr restored under threads, results that pickle, checked numbers used as checked (all
found by a code review)."""
from __future__ import annotations

import csv
import io
import os
import pickle
import subprocess
import sys
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest

import winchocp
from winchocp import caching
from winchocp.numerics import replay as vectorize
from winchocp.ocp import transcription as collocation
from winchocp.simulation import integrators
from winchocp.cli.threshold_cmd import to_csv
from winchocp.models import Circumferential
from winchocp.thresholds import kernel as threshold_kernel

ROOT = Path(__file__).resolve().parents[1]


def test_bounded_cache_forgets_the_least_recently_used():
    gone = []
    cache = caching.BoundedCache("test", 2, on_evict=gone.append)
    cache.put("a", 1)
    cache.put("b", 2)
    assert cache.get("a") == 1          # a is now the most recent
    cache.put("c", 3)                   # evicts b
    assert "b" not in cache and cache.get("a") == 1 and cache.get("c") == 3 and gone == [2]
    cache.clear()
    assert len(cache) == 0 and sorted(gone) == [1, 2, 3]
    caching._REGISTRY.remove(cache)


def test_every_cache_of_built_objects_is_bounded():
    for cache in (integrators._CACHE, integrators._MAP_CACHE, vectorize._CACHE,
                  threshold_kernel._KERNELS, collocation._CACHE):
        assert isinstance(cache, caching.BoundedCache) and 0 < cache.maxsize <= 256
        assert cache in caching._REGISTRY


def test_fresh_model_instances_get_their_own_integrators():
    """The integrator cache is keyed by id(dae); a DAE that gets the id of a collected one
    must not be handed the old integrator (the entry keeps its owner and is checked with
    ``is``: tests/test_methods.py plants such an entry).  Fresh model instances alternating
    an option, whose DAEs are collected and their ids reused, give their own answers."""
    ref = {flag: winchocp.simulate("ex1", {"differentiate_inertia": flag}, t_end=3.0).x[-1]
           for flag in (True, False)}
    assert abs(ref[True] - ref[False]) > 1e-4
    for flag in (True, False, True, False):
        assert winchocp.simulate(Circumferential(), {"differentiate_inertia": flag},
                                 t_end=3.0).x[-1] == pytest.approx(ref[flag], abs=1e-9)


def test_clear_caches_then_simulate_again():
    before = winchocp.simulate("ex1", t_end=2.0, method="cvodes").x[-1]
    winchocp.clear_caches()
    assert all(size == 0 for size in caching.cache_sizes().values())
    assert winchocp.simulate("ex1", t_end=2.0, method="cvodes").x[-1] == before


def test_stderr_is_restored_after_threads():
    """fd 2 is swapped while SUNDIALS runs; threads interleaving the swap left it pointing at
    the temporary sink for good (every later message lost)."""
    child = ("import os, threading, winchocp\n"
             "before = os.readlink('/proc/self/fd/2')\n"
             "def work():\n"
             "    for _ in range(10):\n"
             "        winchocp.simulate('ex1', t_end=1.0)\n"
             "ts = [threading.Thread(target=work) for _ in range(4)]\n"
             "[t.start() for t in ts]; [t.join() for t in ts]\n"
             "os.write(2, b'STILL-ON-STDERR')\n"
             "print(before == os.readlink('/proc/self/fd/2'))\n")
    if not os.path.exists("/proc/self/fd/2"):
        pytest.skip("needs /proc")
    out = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True" and "STILL-ON-STDERR" in out.stderr


def test_child_forked_during_a_redirection_gets_the_real_stderr():
    """A worker forked while another thread had fd 2 redirected kept it pointing into the
    parent's sink (a review)."""
    import threading

    from winchocp.numerics import captured_stderr

    if not os.path.exists("/proc/self/fd/2") or not hasattr(os, "fork"):
        pytest.skip("needs /proc and fork")
    real = os.readlink("/proc/self/fd/2")
    inside, release = threading.Event(), threading.Event()

    def hold():
        with captured_stderr():
            inside.set()
            release.wait(10)
    t = threading.Thread(target=hold)
    t.start()
    assert inside.wait(10)
    pid = os.fork()
    if pid == 0:  # the child: report and leave at once
        os._exit(0 if os.readlink("/proc/self/fd/2") == real else 3)
    _, status = os.waitpid(pid, 0)
    release.set()
    t.join()
    assert os.WEXITSTATUS(status) == 0 and os.readlink("/proc/self/fd/2") == real


def test_optimal_result_pickles_with_its_sampler():
    res = winchocp.optimize("ex1", "time", intervals=12, refine=False, verify_result=False)
    back = pickle.loads(pickle.dumps(res))
    t = np.linspace(0.0, res.T, 9)
    for name in ("x", "S", "M", "omega"):
        assert np.array_equal(back.sample(name, t), res.sample(name, t)), name
    assert back.T == res.T and not back.t.flags.writeable


def test_registered_model_unpickles_as_itself_and_copies_apart():
    import copy

    m = winchocp.get_model("ex3")
    assert pickle.loads(pickle.dumps(m)) is m
    for duplicate in (copy.copy(m), copy.deepcopy(m)):  # a copy to change is not the shared case
        assert duplicate is not m and type(duplicate) is type(m) and duplicate.dae({}) is not m.dae({})
    own = Circumferential()
    own.dae({})
    copy = pickle.loads(pickle.dumps(own))
    assert isinstance(copy, Circumferential) and copy is not own


def test_optimize_uses_the_checked_tolerances():
    """Decimal passes the number check; the raw Decimal was then used (TypeError)."""
    res = winchocp.optimize("ex1", "time", intervals=20, refine=False, verify_result=False, tol=Decimal("1e-3"),
                            state_tol=Decimal("1e-3"), path_tol=Decimal("1e-3"))
    assert res.status == "unverified"  # one uniform mesh, not re-simulated
    assert all(isinstance(v, float) for v in res.tolerances.values() if v is not None)


def test_sweep_csv_quotes_like_csv():
    rows = [{"gr": 0.02, "threshold": float("nan"), "error": 'no threshold: "M" out of range, try --to'}]
    back = list(csv.reader(io.StringIO(to_csv(rows))))
    assert back[0] == ["gr", "threshold", "error"]
    assert back[1][2] == rows[0]["error"] and back[1][0] == "0.02"
