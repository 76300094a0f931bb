"""Every request finishes in bounded time and memory or is refused up front by name.

- ``optimize``: a torque bound that accelerates the rope by more than
  ``MAX_ACCELERATION`` g at the start is refused (the limit from the hand-written
  acceleration of ``tests/reference.py``); at the largest accepted bound the time-optimal
  hoist of every case is solved, optimal, in a bounded number of IPOPT iterations;
  ``max_intervals`` is bounded like ``intervals``.
- ``threshold``: ``grid`` is at most ``MAX_GRID``; at the maximum the threshold is verified
  in a few integrations.
- ``simulate``/``simulate_many``: a run ends with status ``failed`` after the stretch in
  which it passes its budget of steps, events or points (the budgets lowered here so that
  the runs are short; the code paths are those of the real budget), and an output grid
  that alone exceeds the points budget is refused up front.
- The paper's defaults are far inside every budget.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import reference as R
from winchocp import get_model, optimize, simulate, simulate_many, threshold
from winchocp.cli import main
from winchocp.errors import IntegrationError, ParameterError
from winchocp.ocp import MAX_FIRST_INTERVALS, check_request
from winchocp.ocp.problem import MAX_ACCELERATION
from winchocp.simulation import advance as sim
from winchocp.simulation import driver
from winchocp.thresholds.driver import MAX_GRID

CASES = ("ex1", "ex2", "ex3", "ex4")
#: case 3 below its threshold (49.052 N m) with gr = 0.044: the rope oscillates about a stall
#: for ever, a run that never ends by itself
OSCILLATING = {"gr": 0.044}


def torque_limit(case: str, params: dict | None = None) -> float:
    """MAX_ACCELERATION g / (da/dM) at the start (x0, v0 = 0, t = 0), from the hand-written
    acceleration of tests/reference.py (a is affine in M)."""
    c = R.Case(case, params)
    x0, mode = c.p["x0"], c.initial_mode()
    dadM = c.accel(0.0, x0, 0.0, 1.0, mode) - c.accel(0.0, x0, 0.0, 0.0, mode)
    return MAX_ACCELERATION * c.p["g"] / dadM


# -- optimize ---------------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_a_torque_bound_beyond_the_acceleration_limit_is_refused_by_name(case):
    limit = torque_limit(case)
    for Mmax in (limit * (1 + 1e-5), 1e4, 1e20, 9.9e99):
        with pytest.raises(ParameterError) as info:
            check_request(case, "time", {"Mmax": Mmax})
        err = info.value
        assert err.name == "Mmax" and f"more than {MAX_ACCELERATION:g} g" in err.message
    assert limit * (1 - 1e-5) <= largest_accepted(case) <= limit     # rounded down to 6 digits


def test_the_limit_follows_g_so_a_slow_world_refuses_the_default_bound():
    """With g = 0.1 m/s^2 the default 80 N m accelerate case 1's rope at 128 g: refused
    (such a request ran for minutes), while its limit, 12.5 N m, is accepted."""
    with pytest.raises(ParameterError) as info:
        check_request("ex1", "time", {"g": 0.1})
    assert info.value.name == "Mmax" and "128 g" in info.value.message
    assert torque_limit("ex1", {"g": 0.1}) == pytest.approx(12.5, rel=1e-12)
    check_request("ex1", "time", {"g": 0.1, "Mmax": 12.5 * (1 - 1e-6)})


def test_near_the_top_of_the_rope_the_default_bound_stays_accepted():
    """The limit is an acceleration, not a multiple of the holding torque: at x0 = 19.9 m
    the default 80 N m is 326 times case 1's holding torque and 1.3 g."""
    check_request("ex1", "time", {"x0": 19.9})
    assert torque_limit("ex1", {"x0": 19.9}) > 1000.0


def largest_accepted(case: str) -> float:
    """The largest Mmax accepted, as the refusal of a larger one states it."""
    with pytest.raises(ParameterError) as info:
        check_request(case, "time", {"Mmax": 1e4})
    return float(info.value.allowed.split("Mmax <= ")[1].split()[0])


@pytest.mark.parametrize("case", CASES)
def test_at_the_largest_accepted_bound_the_time_optimal_hoist_is_solved(case):
    Mmax = largest_accepted(case)
    check_request(case, "time", {"Mmax": Mmax})
    res = optimize(case, "time", {"Mmax": Mmax})
    assert res.status == "optimal" and res.converged
    assert res.iterations <= 250                      # 33-74 measured
    assert res.verification.x_error <= 1e-7 and res.verification.v_error <= 1e-7
    # the bang arc is short but resolved: full torque first, then the coast with S = 0
    assert [a[0] for a in res.arcs][:2] == ["upper", "taut"] or case == "ex2"


def test_the_cli_refuses_a_torque_bound_beyond_the_limit_with_exit_2(capsys):
    rc = main(["optimize", "ex1", "--set", "Mmax=1e4"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Mmax" in lines[0] and "Mmax <= 1226.24 N m" in lines[0]
    assert "Traceback" not in err


def test_max_intervals_is_bounded_like_the_first_mesh():
    with pytest.raises(ParameterError) as info:
        optimize("ex1", "effort", max_intervals=MAX_FIRST_INTERVALS + 1)
    assert info.value.name == "max_intervals" and f"[2, {MAX_FIRST_INTERVALS}]" in info.value.allowed


# -- threshold --------------------------------------------------------------------------
def test_the_survey_grid_is_bounded():
    with pytest.raises(ParameterError) as info:
        threshold("ex4", grid=MAX_GRID + 1)
    assert info.value.name == "grid" and f"[50, {MAX_GRID}]" in info.value.allowed
    with pytest.raises(ParameterError):
        threshold("ex4", grid=30_000_000)


def test_at_the_largest_grid_the_threshold_is_verified_in_a_few_integrations():
    res = threshold("ex4", grid=MAX_GRID)
    assert res.status == "verified" and res.integrations <= 10     # 4-5 measured
    assert res.threshold == pytest.approx(threshold("ex4").threshold, rel=1e-10)


# -- simulate ---------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["idas", "cvodes"])
def test_a_run_that_never_ends_stops_at_its_step_budget(monkeypatch, method):
    monkeypatch.setattr(sim, "MAX_STEPS", 20_000)
    with pytest.raises(IntegrationError) as info:
        simulate("ex3", OSCILLATING, method=method, t_end=1e150)
    tr = info.value.result
    assert tr.status == "failed" and "MAX_STEPS = 20,000" in tr.message and "shorter t_end" in tr.message
    assert 20_000 < tr.stats.steps <= 3 * 20_000           # one doubled stretch past the budget
    assert tr.t_final < 1e4 and tr.t.size < 10_000
    again = simulate("ex3", OSCILLATING, method=method, t_end=1e150, raise_on_failure=False)
    assert again.status == "failed" and again.t_final == tr.t_final


def test_runs_of_a_batch_leave_the_lockstep_and_stop_at_their_step_budget(monkeypatch):
    monkeypatch.setattr(sim, "MAX_STEPS", 20_000)
    batch = simulate_many("ex3", [OSCILLATING, {"gr": 0.043}, {}], method="cvodes", t_end=1e150)
    assert [tr.status for tr in batch] == ["failed", "failed", "fully_wound"]
    for tr in batch[:2]:
        assert "MAX_STEPS" in tr.message and 20_000 < tr.stats.steps <= 3 * 20_000
    alone = simulate("ex3", {}, method="cvodes", t_end=1e150)
    assert np.array_equal(alone.x, batch[2].x)


def test_a_run_stops_at_its_event_budget(monkeypatch):
    monkeypatch.setattr(sim, "MAX_EVENTS", 50)
    tr = simulate("ex3", OSCILLATING, t_end=1e4, raise_on_failure=False)
    assert tr.status == "failed" and "MAX_EVENTS = 50" in tr.message
    assert 50 <= len(tr.events) <= 2 * 50 and all(e.name == "stalled" for e in tr.events)


def test_a_run_stops_at_its_points_budget_where_the_grid_did_not_foresee_it(monkeypatch):
    """The up-front estimate counts the doubling stretches and the torque steps; stretches
    it does not foresee (mode switches, retries) meet the same budget as the run goes."""
    monkeypatch.setattr(sim, "MAX_RUN_POINTS", 1_000)
    monkeypatch.setattr(driver, "_check_run_points", lambda *args: None)
    tr = simulate("ex3", OSCILLATING, t_end=1e4, raise_on_failure=False)
    assert tr.status == "failed" and "MAX_RUN_POINTS = 1,000" in tr.message and "n_points" in tr.message
    assert 1_000 < tr.t.size <= 1_000 + 400


def test_an_output_grid_beyond_the_points_budget_is_refused_up_front(monkeypatch):
    span = get_model("ex3").t_end
    with pytest.raises(ParameterError) as info:     # 3 stretches of 10**6 intervals
        simulate("ex3", OSCILLATING, t_end=3 * span, n_points=sim.MAX_POINTS)
    assert info.value.name == "n_points" and "n_points <= 666666" in info.value.allowed
    breaks = np.linspace(0.0, 60.0, 6_001)         # 6,000 torque steps of 401 points each
    with pytest.raises(ParameterError) as info:
        simulate("ex1", torque=(breaks, np.full(6_000, 60.0)))
    assert info.value.name == "torque" and "at most 4997 torque steps" in info.value.allowed
    # the largest accepted grid runs to its end within the budget
    monkeypatch.setattr(sim, "MAX_RUN_POINTS", 2 * 400 + 1)
    tr = simulate("ex3", OSCILLATING, t_end=2 * span)
    assert tr.status == "t_end" and tr.t.size == 2 * 400 + 1
    with pytest.raises(ParameterError) as info:
        simulate("ex3", OSCILLATING, t_end=2 * span * (1 + 1e-9))
    assert info.value.name == "n_points"


def test_no_t_end_is_refused_for_its_length_alone():
    """The budget is the work, not the simulated time: a calm run over 1e150 s (case 1 winds
    its rope in seconds) and a slow one (case 2 with g = 0.5 creeps for 2.6e4 s) finish."""
    assert simulate("ex1", t_end=1e150).status == "fully_wound"
    slow = simulate("ex2", {"g": 0.5, "M": 2.5 * (1 + 1e-6)}, method="cvodes", t_end=1e6)
    assert slow.status == "fully_wound" and slow.stats.steps < sim.MAX_STEPS / 100


# -- the paper's defaults ---------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_the_paper_defaults_are_far_inside_every_budget(case):
    for method in ("idas", "cvodes"):
        tr = simulate(case, method=method)
        assert tr.stats.steps * 500 < sim.MAX_STEPS and len(tr.events) * 1000 < sim.MAX_EVENTS
        assert tr.t.size * 1000 < sim.MAX_RUN_POINTS
    assert 80.0 * 5 < torque_limit(case)            # the default Mmax, 7 times below at least
    check_request(case, "time")
    assert not math.isnan(threshold(case, verify=False).threshold)
