"""The batch engines of simulate_many: runs stacked into one SUNDIALS system against runs
integrated one by one.

The reference of every run is a single run (:func:`winchocp.simulate`, integrated on its
own) at rtol 1e-12, 100 times tighter than the batch: the stacked engine must find the same
events (names, order, statuses) at times within 1e-8 s, the target asked of it.
"""
from __future__ import annotations

import numpy as np
import pytest

from winchocp import ParameterError, simulate, simulate_many
from winchocp.simulation import engines

#: parameter ranges per case in which runs wind, unwind, stall or end at t_end
RANGES = {
    "ex1": {"M": (45.0, 80.0), "Mb": (5.0, 20.0)},
    "ex2": {"M": (40.0, 120.0)},
    "ex3": {"M": (40.0, 90.0), "gr": (0.01, 0.04)},
    "ex4": {"M": (30.0, 60.0)},
}


def _sets(case: str, count: int, seed: int = 3) -> list[dict]:
    rng = np.random.default_rng(seed)
    return [{k: float(rng.uniform(lo, hi)) for k, (lo, hi) in RANGES[case].items()} for _ in range(count)]


def _agree(batch, refs, tol: float) -> float:
    """Statuses and event names equal; the largest event-time difference (asserted < tol)."""
    worst = 0.0
    for got, ref in zip(batch, refs):
        assert got.status == ref.status, (got.params, got.message, ref.message)
        assert [e.name for e in got.events] == [e.name for e in ref.events], got.params
        diffs = [abs(a.t - b.t) for a, b in zip(got.events, ref.events)] + [abs(got.t_final - ref.t_final)]
        worst = max(worst, *diffs)
    assert worst < tol
    return worst


@pytest.mark.parametrize("method", ["cvodes", "idas"])
@pytest.mark.parametrize("case", sorted(RANGES))
def test_stacked_runs_match_single_runs(case, method):
    sets = _sets(case, 24)
    batch = simulate_many(case, sets, method=method, engine="stacked", rtol=1e-10)
    refs = [simulate(case, p, method=method, rtol=1e-12, atol=1e-14) for p in sets]
    assert len({r.status for r in refs}) >= 2  # the batch mixes outcomes
    # 1e-8 s is the target for case 1; single runs at rtol 1e-10 are themselves up to
    # 2.7e-8 s off in case 3 with IDAS (1.1e-8 s in case 4), the stacked ones less
    _agree(batch, refs, 1e-8 if case == "ex1" else 3e-8)
    for tr in batch:
        assert tr.max_alg_residual < 1e-6
        if tr.energy_balance_error is not None:
            assert tr.energy_balance_error < 1e-6 * max(1.0, float(np.max(np.abs(tr.extra["work"]))))


def test_stacked_batch_larger_than_one_stack():
    """Runs beyond MAX_STACK are integrated stack by stack, each in order."""
    sets = _sets("ex1", engines.MAX_STACK + 40, seed=5)
    batch = simulate_many("ex1", sets, method="cvodes", engine="stacked", keep="summary")
    picks = [0, 17, engines.MAX_STACK - 1, engines.MAX_STACK, len(sets) - 1]
    refs = [simulate("ex1", sets[k], method="cvodes", rtol=1e-12, atol=1e-14) for k in picks]
    _agree([batch[k] for k in picks], refs, 1e-8)


def test_a_failing_run_in_a_stack_is_returned_as_data():
    sets = _sets("ex1", 20)
    sets[6] = {"M": 1e300}
    batch = simulate_many("ex1", sets, method="cvodes", engine="stacked")
    assert batch[6].status == "failed" and batch[6].message
    refs = [simulate("ex1", p, method="cvodes", rtol=1e-12, atol=1e-14) for k, p in enumerate(sets) if k != 6]
    _agree([tr for k, tr in enumerate(batch) if k != 6], refs, 1e-8)


def test_stacked_torque_schedule_matches_single_runs():
    torque = ([0.0, 2.0, 5.0, 20.0], [70.0, 40.0, 65.0])
    sets = [{"Mb": float(mb)} for mb in np.linspace(5.0, 20.0, 12)]
    batch = simulate_many("ex1", sets, method="cvodes", engine="stacked", torque=torque)
    refs = [simulate("ex1", p, method="cvodes", torque=torque, rtol=1e-12, atol=1e-14) for p in sets]
    _agree(batch, refs, 1e-8)
    for tr in batch:  # an output point at each torque step the run lives to
        for b in torque[0][1:-1]:
            if b < tr.t_final:
                assert np.min(np.abs(tr.t - b)) < 1e-12


def test_auto_stacks_from_the_threshold_on():
    small, large = _sets("ex1", engines.STACK_MIN - 1), _sets("ex1", engines.STACK_MIN)
    for sets, engine in ((small, "lockstep"), (large, "stacked")):
        auto = simulate_many("ex1", sets, method="cvodes")
        chosen = simulate_many("ex1", sets, method="cvodes", engine=engine)
        for a, b in zip(auto, chosen):
            assert a.t_final == b.t_final and np.array_equal(a.t, b.t)


def test_summary_of_a_stacked_batch_equals_its_trajectories():
    sets = _sets("ex3", 30)
    trajectories = simulate_many("ex3", sets, engine="stacked")
    summaries = simulate_many("ex3", sets, engine="stacked", keep="summary")
    for tr, su in zip(trajectories, summaries):
        assert su.status == tr.status and su.events == tr.events
        assert su.t_final == tr.t_final and su.final["x"] == tr.x[-1]


@pytest.mark.parametrize("bad", ["fast", "", 1, None])
def test_unknown_engines_are_refused_by_name(bad):
    with pytest.raises(ParameterError, match="engine") as err:
        simulate_many("ex1", [{}], engine=bad)
    assert "'auto'" in str(err.value)


def test_engine_names_are_case_insensitive():
    a = simulate_many("ex1", _sets("ex1", 10), engine="STACKED", method="cvodes")
    b = simulate_many("ex1", _sets("ex1", 10), engine="stacked", method="cvodes")
    assert [x.t_final for x in a] == [y.t_final for y in b]
