"""simulate_many(..., keep="summary"): one RunSummary per run instead of a Trajectory.

A summary holds the fields of the run's trajectory without its arrays, so the reference of
every test here is the Trajectory that ``keep="trajectory"`` returns for the same run: the
values must be identical, bit for bit, in every case, with both methods, with failed runs
and torque schedules.  The batch is simulated in chunks (``CHUNK_RUNS`` runs, each chunk
in lockstep) and reduced to summaries chunk by chunk, in this process or on workers;
``progress(done, total)`` is called after each chunk.  The memory test runs in a fresh
process (the peak RSS of this one is whatever the other tests left), with 5,000 runs and a
proportional bound; ``benchmarks/bench_memory.py`` measures the full 20,000 runs.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import pickle
import struct
import subprocess
import sys
import textwrap
from collections.abc import Mapping

import numpy as np
import pytest

from winchocp import ParameterError, simulate_many
from winchocp.results import EventRecord, RunSummary, SolverStats, Trajectory
from winchocp.results.base import Record
from winchocp.simulation import driver

METHODS = ("idas", "cvodes")
#: per case: parameter sets mixing option sets, events, a start on a terminal guard and
#: integrator failures (M = 1e300 overflows at once); a torque schedule that runs normally
#: and one that fails at its break (a torque of 1e300 N m after t1)
SETS = {
    "ex1": [{}, {"M": 50.0}, {"M": 49.04}, {"M": 49.6, "differentiate_inertia": True},
            {"x0": 10.0, "v0": -5.0, "M": -20.0}, {"M": 1e300}, {"g": 1e150}, {"Mb": 5.0, "M": 70.0}],
    "ex2": [{}, {"flux": "pickup"}, {"M": 30.0, "x0": 60.0}, {"flux": "pickup", "M": 30.0, "x0": 60.0},
            {"M": 30.0, "x0": 55.0, "v0": 4.0}, {"M": 1e300}],
    "ex3": [{}, {"bending": True}, {"kinematics": "paper", "gr": 0.044}, {"inertia": "paper-components"},
            {"M": 1e300}, {"M": 20.0}],
    "ex4": [{"M": 40.25}, {"M": 40.254}, {"M": 41.0, "alpha": 0.05}, {"M": 1e300}, {"M": 0.0}],
}
#: per case: (t1 s, torque before t1, after t1 N m) and parameter sets for the schedules
SCHEDULES = {"ex1": (2.0, 60.0, 45.0, [{}, {"Mb": 5.0}, {"differentiate_inertia": True, "m": 25.0}]),
             "ex2": (5.0, 60.0, 75.0, [{}, {"flux": "pickup"}, {"x0": 55.0, "v0": 4.0}]),
             "ex3": (2.0, 60.0, 40.0, [{}, {"bending": False}, {"gr": 0.044}]),
             "ex4": (2.0, 41.0, 38.0, [{}, {"alpha": 0.05}, {"Mb": 12.0}])}
#: the work counters of SolverStats: the steps and evaluations are read only where a stretch
#: is integrated alone, and a failed mapped call is counted, then redone run by run
COUNTERS = ("integrator_calls", "steps", "rhs_evals", "jac_evals")


def identical(a, b, where: str = "") -> None:
    """``a`` and ``b`` are the same value: floats bit for bit (NaN included), mappings with
    the same keys in the same order, records field by field."""
    if isinstance(a, float) or isinstance(b, float):
        assert type(a) is float and type(b) is float, (where, a, b)
        assert struct.pack("<d", a) == struct.pack("<d", b), (where, a, b)
    elif isinstance(a, Mapping):
        assert isinstance(b, Mapping) and list(a) == list(b), (where, a, b)
        for k in a:
            identical(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), (where, a, b)
        for k, (x, y) in enumerate(zip(a, b)):
            identical(x, y, f"{where}[{k}]")
    elif isinstance(a, Record):
        assert type(a) is type(b), (where, a, b)
        for f in dataclasses.fields(a):
            identical(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    else:
        assert type(a) is type(b) and a == b, (where, a, b)


def assert_summarises(summary: RunSummary, tr: Trajectory, counters: bool = True) -> None:
    """Every field of ``summary`` is the same field (or property) of ``tr``; without
    ``counters`` the work counters of ``stats`` are left out."""
    for f in dataclasses.fields(RunSummary):
        mine, theirs = getattr(summary, f.name), getattr(tr, f.name)
        if f.name == "stats" and not counters:
            mine, theirs = (dataclasses.replace(s, **dict.fromkeys(COUNTERS, 0)) for s in (mine, theirs))
        identical(mine, theirs, f.name)
    assert summary.success == tr.success


@pytest.fixture
def chunk(monkeypatch):
    """Set the chunk size of keep="summary" batches for one test."""
    return lambda runs: monkeypatch.setattr(driver, "CHUNK_RUNS", runs)


# -- the values -----------------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case", sorted(SETS))
def test_summaries_are_the_trajectories_fields(case, method):
    """Every field equals the trajectory's of the same run, for every kind of run of a case
    (events, option sets mixed in one batch, failures) and under a torque schedule, with
    the schedule's torque in params (None) as in the trajectory."""
    t1, m1, m2, scheduled = SCHEDULES[case]
    calls = [dict(), dict(torque=([0.0, t1, 2 * t1], [m1, m2])), dict(torque=([0.0, t1, 2 * t1], [m1, 1e300]))]
    for kwargs in calls:
        sets = scheduled if kwargs else SETS[case]
        summaries = simulate_many(case, sets, method=method, keep="summary", **kwargs)
        trajectories = simulate_many(case, sets, method=method, **kwargs)
        assert len(summaries) == len(sets)
        for s, tr in zip(summaries, trajectories):
            assert type(s) is RunSummary
            assert_summarises(s, tr)
            identical(RunSummary.of(tr), s)
            assert s.summary() == tr.summary()
    # the schedule of the last call fails at t1 (unless a run ends before)
    assert "failed" in {tr.status for tr in trajectories} and t1 in {tr.t_final for tr in trajectories}


def test_the_kinds_of_runs_are_there():
    """The batches above hold what they claim: several terminal events, runs ended at the
    start, failures, a mode switch (case 2) and recorded events."""
    seen = {case: [tr for m in METHODS for tr in simulate_many(case, SETS[case], method=m)] for case in SETS}
    for case, runs in seen.items():
        assert "failed" in {tr.status for tr in runs}, case
        assert len({tr.status for tr in runs}) >= 2, case
    assert any(tr.t_final == 0.0 and tr.status != "failed" for tr in seen["ex1"])
    assert any(e.name == "ground_cleared" for tr in seen["ex2"] for e in tr.events)
    assert len({tuple(sorted(tr.options.items())) for tr in seen["ex3"]}) == 4


def test_a_summary_is_a_frozen_result():
    tr = simulate_many("ex2", [{"M": 30.0, "x0": 55.0, "v0": 4.0}], method="cvodes")[0]
    s = simulate_many("ex2", [{"M": 30.0, "x0": 55.0, "v0": 4.0}], method="cvodes", keep="summary")[0]
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.t_final = 1.0
    assert s.to_dict() == {**tr.report(), "rtol": tr.rtol, "atol": tr.atol}
    assert list(s.to_dict()) == [k for k in tr.report() if k != "t_final_error"] + ["rtol", "atol", "t_final_error"]
    assert json.loads(s.to_json()) == s.to_dict()
    assert s.event("ground_cleared") == tr.event("ground_cleared") and isinstance(s.events[0], EventRecord)
    assert isinstance(s.stats, SolverStats) and s.success
    text = repr(s)
    assert "\n" not in text and len(text) < 200 and text.startswith("<RunSummary ex2: ")
    assert f"t = {tr.t_final:.6g} s (cvodes)" in text and "ground_cleared" in text
    back = pickle.loads(pickle.dumps(s))
    identical(back, s)
    assert len(pickle.dumps(s)) < 10_000


def test_final_state_and_time_are_the_last_point():
    """Independently of Trajectory.final: the last entries of the arrays."""
    tr = simulate_many("ex3", [{}], method="idas")[0]
    s = simulate_many("ex3", [{}], method="idas", keep="summary")[0]
    assert s.t_final == tr.t[-1] and s.final == {k: getattr(tr, k)[-1] for k in ("x", "v", "S", "omega", "r")}


# -- chunks, progress, workers --------------------------------------------------------------
def test_chunks_are_simulated_one_after_another(chunk):
    """In chunks of 3, the summaries are the trajectories of the same chunks, bit for bit;
    against one batch of everything only the work counters of ``stats`` may differ (steps
    are read where a stretch is integrated alone, and a failed mapped call is redone run by
    run: which depends on the other runs of the batch)."""
    chunk(3)
    sets = SETS["ex2"] + SETS["ex2"][:4]
    calls = []
    summaries = simulate_many("ex2", sets, method="cvodes", keep="summary", progress=lambda *a: calls.append(a),
                              engine="lockstep")
    assert calls == [(3, 10), (6, 10), (9, 10), (10, 10)]
    by_chunk = [tr for k in range(0, len(sets), 3) for tr in simulate_many("ex2", sets[k:k + 3], method="cvodes")]
    whole = simulate_many("ex2", sets, method="cvodes", engine="lockstep")
    for s, a, b in zip(summaries, by_chunk, whole):
        assert_summarises(s, a)
        assert_summarises(s, b, counters=False)


def test_workers_send_back_the_serial_summaries(chunk):
    """On two worker processes (and through a map-like callable) the chunks are the serial
    ones, so the summaries are identical to the serial ones, counters included; progress
    is called as each chunk arrives, in order."""
    chunk(20)
    rng = np.random.default_rng(3)
    sets = [{"M": float(M), "Mb": float(mb)} for M, mb in zip(rng.uniform(45, 80, 90), rng.uniform(5, 20, 90))]
    sets[7] = sets[50] = {"M": 1e300}
    serial = simulate_many("ex1", sets, method="cvodes", keep="summary")
    for workers in (2, map):
        calls = []
        parallel = simulate_many("ex1", sets, method="cvodes", keep="summary", workers=workers,
                                 progress=lambda *a: calls.append(a))
        assert calls == [(20, 90), (40, 90), (60, 90), (80, 90), (90, 90)]
        for a, b in zip(serial, parallel):
            identical(a, b)
    assert parallel[7].status == "failed" and parallel[8].success


def test_progress_with_keep_trajectory_and_empty_batches():
    """keep="trajectory" is one batch here (after it, one call) and one share per worker;
    an empty batch has no chunk and no call."""
    calls = []
    sets = [{"M": 50.0 + k / 10} for k in range(70)]
    simulate_many("ex1", sets[:5], method="cvodes", progress=lambda *a: calls.append(a))
    assert calls == [(5, 5)]
    calls.clear()
    simulate_many("ex1", sets, method="cvodes", workers=2, progress=lambda *a: calls.append(a))
    assert calls == [(35, 70), (70, 70)]
    for keep in ("trajectory", "summary"):
        assert simulate_many("ex1", [], keep=keep, progress=lambda *a: calls.append(a)) == []
    assert calls == [(35, 70), (70, 70)]


# -- the arguments --------------------------------------------------------------------------
@pytest.mark.parametrize("keep", ["summary", "Summary", "SUMMARY", "trajectory", "Trajectory"])
def test_keep_in_any_letter_case(keep):
    out = simulate_many("ex1", [{}], method="cvodes", keep=keep)
    assert type(out[0]) is (RunSummary if keep.lower() == "summary" else Trajectory)


@pytest.mark.parametrize("bad", ["summaries", "", "traj", None, 1, True, ["summary"]])
def test_keep_is_checked(bad):
    with pytest.raises(ParameterError) as info:
        simulate_many("ex1", [{}], keep=bad)
    assert info.value.name == "keep" and info.value.allowed == "'trajectory' or 'summary'"


@pytest.mark.parametrize("bad", [1, "print", [print], True])
def test_progress_is_checked(bad):
    with pytest.raises(ParameterError) as info:
        simulate_many("ex1", [{}], progress=bad)
    assert info.value.name == "progress"


# -- memory ---------------------------------------------------------------------------------
RUNS = 5_000
#: 200 MB for 20,000 runs, in proportion
BOUND_MB = 200.0 * RUNS / 20_000

_MEMORY_SCRIPT = textwrap.dedent("""
    import pickle, resource, sys
    import numpy as np
    import winchocp
    runs = int(sys.argv[1])
    rng = np.random.default_rng(11)
    sets = [{"M": float(M), "Mb": float(mb)} for M, mb in zip(rng.uniform(45, 80, runs), rng.uniform(5, 20, runs))]
    winchocp.simulate_many("ex1", sets[:100], method="cvodes", rtol=1e-10, keep="summary")  # build, warm up
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    out = winchocp.simulate_many("ex1", sets, method="cvodes", rtol=1e-10, keep="summary")
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    statuses = sorted({s.status for s in out})
    print(len(out), (after - before) / 1024, len(pickle.dumps(out)) / len(out), *statuses)
""")


def test_memory_does_not_grow_with_the_batch():
    """5,000 random runs of case 1 (M in [45, 80] N m, Mb in [5, 20] kg, CVODES at rtol
    1e-10) with keep="summary" raise the peak RSS of a fresh process by less than 50 MB
    (200 MB for 20,000 runs, in proportion: ``benchmarks/bench_memory.py`` measures those),
    and the summaries pickle to under 10 KB a run."""
    env = dict(os.environ, PYTHONHASHSEED="0")
    done = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, str(RUNS)], capture_output=True, text=True,
                          env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    count, added_mb, pickled, *statuses = done.stdout.split()
    assert int(count) == RUNS
    assert {"fully_wound", "rope_unwound"} <= set(statuses)
    assert float(added_mb) < BOUND_MB, f"{float(added_mb):.1f} MB"
    assert float(pickled) < 10_000
    assert math.isfinite(float(added_mb))
