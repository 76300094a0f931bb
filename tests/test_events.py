"""Events: every kind fires where the scipy reference (tests/reference.py) says.

Runs at rtol = 1e-12, atol = 1e-14 (the reference: DOP853 at the same tolerances, events by
scipy's root finder on the dense output).  Event times must agree to 1e-8 s, except in
case 4, where a state error made at time s grows like cosh(k (t - s)) (the model is linear,
see reference.case4_k): there the bound is the guard error 100 rtol l cosh(k t) divided by
the guard's rate (reference.event_time_tolerance) -- 4e-5 s for fully_wound at t = 18.8 s.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import reference as R
from winchocp import simulate

RTOL, ATOL = 1e-12, 1e-14
METHODS = ("idas", "cvodes")
T_EVENT = 1e-8  # s

SCENARIOS = {
    # name: (case, params, expected event names, expected status)
    "fully_wound": ("ex1", {}, ["fully_wound"], "fully_wound"),
    "rope_unwound-paper": ("ex2", {"M": 30, "x0": 60, "flux": "paper"}, ["rope_unwound"], "rope_unwound"),
    "rope_unwound-pickup": ("ex2", {"M": 30, "x0": 60, "flux": "pickup"}, ["rope_unwound"],
                            "rope_unwound"),
    "ground_cleared": ("ex2", {}, ["ground_cleared", "fully_wound"], "fully_wound"),
    "ground_touched": ("ex2", {"M": 30, "x0": 55, "v0": 4, "flux": "paper"},
                       ["ground_cleared", "stalled", "ground_touched", "rope_unwound"], "rope_unwound"),
    "ground_touched-pickup": ("ex2", {"M": 30, "x0": 55, "v0": 4, "flux": "pickup"},
                              ["ground_cleared", "stalled", "ground_touched", "rope_unwound"],
                              "rope_unwound"),
    "boundary-start-winding": ("ex2", {"x0": 60, "M": 60}, ["fully_wound"], "fully_wound"),
    "stalled-ex3": ("ex3", {"gr": 0.044, **R.PAPER_OPTIONS["ex3"]}, ["stalled", "stalled"], "t_end"),
    "stalled-ex3-annulus": ("ex3", {"gr": 0.044, "inertia": "annulus", "bending": False},
                            ["stalled", "stalled"], "t_end"),
    "ex4-40.25": ("ex4", {"M": 40.25}, ["drum_reversed", "stalled", "rope_unwound"], "rope_unwound"),
    "ex4-40.254": ("ex4", {"M": 40.254}, ["drum_reversed", "fully_wound"], "fully_wound"),
    # from rest just above the holding torque: the growing radius turns the drum back after
    # 8 ms (v and omega rise from exactly 0 and fall back), the rope runs off at 12 ms -- all
    # in the first output interval; once only rope_unwound was seen, and at t = 0
    "ex4-just-above-holding": ("ex4", {"M": 19.7}, ["drum_reversed", "stalled", "rope_unwound"],
                               "rope_unwound"),
    # closer still: the rope rises 5 nm, turns back at 2 ms and runs off at 3.06 ms; the
    # secant on the first-interval bracket crept from its low end 2 us a step, ran out of
    # iterations and rope_unwound was reported at the grid point t = 0.05 s with x = v = 0
    # (an independent fuzz)
    "ex4-nm-rise": ("ex4", {"M": 19.64}, ["drum_reversed", "stalled", "rope_unwound"], "rope_unwound"),
    # slack: S/ms = a + g + f crosses 0 downward
    "slack-ex1-paying-out": ("ex1", {"x0": 10, "v0": -5, "M": -20}, ["slack"], "slack"),
    # winding fast against a strong negative torque: the flux force rho v^2 falls with v
    # faster than the hanging part's weight share grows (x0 = 40 so that Mb/2 + rho x is big)
    "slack-ex2-winding": ("ex2", {"x0": 40, "v0": 10, "M": -150}, ["slack"], "slack"),
    "slack-ex2-after-stall": ("ex2", {"v0": 10, "M": -15}, ["stalled", "slack"], "slack"),
    "slack-ex2-after-stall-pickup": ("ex2", {"v0": 10, "M": -15, "flux": "pickup"},
                                     ["stalled", "slack"], "slack"),
    "slack-ex4": ("ex4", {"x0": 15, "v0": -5, "M": -22, "alpha": 0.01}, ["slack"], "slack"),
    # from rest at x0 = 0 just above m g r0: the oscillation is time-reversible and returns
    # to x = 0 with v = 0 exactly (a graze, not rope_unwound); CVODES at rtol 1e-10 used to
    # end it with rope_unwound at 11.898 s (found by an independent fuzz)
    # the same at other data, on a 40 s run: a graze at 12.7 s was the stretch's first
    # stopping crossing, and once dropped it hid the stall after it (review)
    "graze-ex3-long": ("ex3", {"l": 53.25099338657844, "m": 14.390254579953776, "Mb": 33.892073468774456,
                               "r0": 0.13290145329482025, "gr": 0.025005879859865673, "M": 19.07142810527443,
                               **R.PAPER_OPTIONS["ex3"]},
                       ["stalled", "stalled"], "t_end"),
    "graze-ex3": ("ex3", {"l": 56.79814558301812, "m": 77.49232342378966, "Mb": 35.96218374790618,
                          "r0": 0.15457611424885373, "gr": 0.04167139608334305, "M": 118.52522913195793,
                          **R.PAPER_OPTIONS["ex3"]},
                  ["stalled", "stalled"], "t_end"),
}

_RUNS: dict = {}


def run(key, method):
    if (key, method) not in _RUNS:
        case, params, _, _ = SCENARIOS[key]
        _RUNS[key, method] = simulate(case, params, method=method, rtol=RTOL, atol=ATOL)
    return _RUNS[key, method]


def ref_of(key):
    case, params, _, _ = SCENARIOS[key]
    return R.cached(case, params)


def time_tolerance(case, params, ev, rtol=RTOL):
    if case != "ex4":  # at the default rtol 1e-10: measured <= 2e-8 s in test_simulate
        return T_EVENT if rtol <= RTOL else 1e-7
    l = {**R.DEFAULTS[case], **params}["l"]
    tol_x = 100 * rtol * l * math.cosh(R.case4_k() * ev[1])
    return max(T_EVENT, R.event_time_tolerance(R.cached(case, params), ev, tol_x, tol_x))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("key", list(SCENARIOS))
def test_events_match_reference(key, method):
    case, params, names, status = SCENARIOS[key]
    ref, tr = ref_of(key), run(key, method)
    # the scenario is what the reference says, and the package agrees
    assert ref.names() == names and ref.status == status
    assert [e.name for e in tr.events] == names
    assert tr.status == status
    for e, er in zip(tr.events, ref.events):
        tol = time_tolerance(case, params, er)
        assert abs(e.t - er[1]) <= tol, (e.name, e.t - er[1], tol)
        # the recorded state is the reference state there (to the same accuracy)
        assert abs(e.x - er[2]) <= 1e-7 + abs(er[3]) * tol, e.name
        assert abs(e.v - er[3]) <= 1e-7 + 10 * tol, e.name


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("key", list(SCENARIOS))
def test_terminal_events_end_the_run(key, method):
    """A terminal event is the last event and the last point; continue/switch ones are not."""
    case, params, names, status = SCENARIOS[key]
    tr = run(key, method)
    terminal = {"fully_wound", "rope_unwound", "slack"}
    for e in tr.events[:-1]:
        assert e.name not in terminal
        assert tr.t[-1] > e.t  # the run went on past a non-terminal event
        assert np.any(tr.t > e.t + 1e-3)
    # events are in time order and none lies past the end of the run
    assert all(a.t <= b.t for a, b in zip(tr.events, tr.events[1:]))
    assert all(e.t <= tr.t[-1] for e in tr.events)
    last = tr.events[-1]
    if status == "t_end":
        assert last.name not in terminal
        assert tr.t[-1] == pytest.approx(R.T_END[case], abs=1e-12)
    else:
        assert last.name == status == tr.status
        assert tr.t[-1] == last.t and tr.x[-1] == last.x and tr.v[-1] == last.v
        assert np.all(np.diff(tr.t) >= 0)
        assert f"at t = {last.t:.10g} s" in tr.message
    # the guard is (numerically) zero at the final point of a terminal event
    if status == "fully_wound":
        assert tr.x[-1] == pytest.approx({**R.DEFAULTS[case], **params}["l"], abs=1e-9)
    elif status == "rope_unwound":
        assert abs(tr.x[-1]) < 1e-9
    elif status == "slack":
        assert abs(tr.taut[-1]) < 1e-8 and abs(tr.S[-1]) < 1e-6
        assert np.all(tr.taut[:-1] > 0)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("key", [k for k in SCENARIOS if k.startswith("slack")])
def test_slack_is_where_tension_per_hanging_mass_vanishes(key, method):
    """taut = S/ms = a + g + f from the hand-written formulas at the reference event state,
    and the package's own S/ms, both vanish at the event; the motion there is the
    reference's (winding for slack-ex2-winding: v > 0)."""
    case, params, _, _ = SCENARIOS[key]
    tr, ref = run(key, method), ref_of(key)
    ev = ref.event("slack")
    c = ref.case
    mode = int(ref.mode(ev[1] - 1e-9)[0])
    assert abs(c.taut(ev[1], ev[2], ev[3], params["M"], mode)) < 1e-9
    np.testing.assert_allclose(tr.S / tr.ms, tr.taut, rtol=1e-10, atol=1e-10)
    assert tr.S[-1] / tr.ms[-1] == pytest.approx(0.0, abs=1e-8)
    if key == "slack-ex2-winding":
        assert tr.events[-1].v > 5.0 and np.all(tr.v > 0)


@pytest.mark.parametrize("method", METHODS)
def test_ground_cleared_switches_the_mode(method):
    """Case 2 winding: mode 0 (ms = rho h, flux) until x = l - h, then mode 1
    (ms = m (l - x)/l, no flux); S jumps at the switch (flux force rho v^2 and the change of
    a); the trajectory keeps the pre-switch value at the event point."""
    tr, ref = run("ground_cleared", method), ref_of("ground_cleared")
    te = tr.event("ground_cleared").t
    before, after = tr.t <= te, tr.t > te
    assert np.all(tr.mode[before] == 0) and np.all(tr.mode[after] == 1)
    np.testing.assert_allclose(tr.ms[before], 20.0, rtol=1e-14)
    np.testing.assert_allclose(tr.ms[after], 80.0 - tr.x[after], rtol=1e-12)
    assert np.all(tr.x[before] <= 60.0 + 1e-9) and np.all(tr.x[after] > 60.0)
    # S just after the switch (reference state, mode 1) vs the last point before it (mode 0)
    ev = ref.event("ground_cleared")
    c = ref.case
    S0 = c.tension(ev[1], ev[2], ev[3], 60.0, 0)
    S1 = c.tension(ev[1], ev[2], ev[3], 60.0, 1)
    # jump S0 - S1 = ms f + ms (a0 - a1), ms = 20 in both modes there, ms f = rho v^2 = v^2
    a0, a1 = c.accel(ev[1], ev[2], ev[3], 60.0, 0), c.accel(ev[1], ev[2], ev[3], 60.0, 1)
    assert S0 - S1 == pytest.approx(ev[3] ** 2 + 20.0 * (a0 - a1), rel=1e-12)
    assert tr.S[before][-1] == pytest.approx(S0, rel=1e-8)


@pytest.mark.parametrize("method", METHODS)
def test_ground_touched_switches_back(method):
    tr = run("ground_touched", method)
    cleared, touched = tr.event("ground_cleared"), tr.event("ground_touched")
    stall = tr.event("stalled")
    assert cleared.t < stall.t < touched.t
    assert cleared.v > 0 and touched.v < 0
    assert cleared.x == pytest.approx(60.0, abs=1e-9) and touched.x == pytest.approx(60.0, abs=1e-9)
    seg1 = (tr.t > cleared.t) & (tr.t <= touched.t)
    assert np.all(tr.mode[tr.t <= cleared.t] == 0)
    assert np.all(tr.mode[seg1] == 1)
    assert np.all(tr.mode[tr.t > touched.t] == 0)


def test_start_on_the_ground_boundary_takes_the_direction_of_motion():
    """x0 = l - h at rest: M = 30 < ms g r pays out (mode 0 from the start), M = 60 winds
    (mode 1 from the start)."""
    down = run("rope_unwound-paper", "idas")
    assert np.all(down.mode == 0)
    up = run("boundary-start-winding", "idas")
    assert np.all(up.mode == 1)


@pytest.mark.parametrize("method", METHODS)
def test_stalled_is_not_terminal_and_v_changes_sign(method):
    tr = run("stalled-ex3", method)
    assert tr.status == "t_end"
    for e in tr.events:
        assert e.name == "stalled" and abs(e.v) < 1e-9
        i = np.searchsorted(tr.t, e.t)
        assert tr.v[i - 1] > 0 > tr.v[i]
    # oscillation at the boundary (paper, gr = 0.044): x goes back and forth, stays in (0, l)
    assert np.all(tr.x[1:] > 0) and tr.x.max() < 20


@pytest.mark.parametrize("method", METHODS)
def test_paper_statements_case4(method):
    """M = 40.254 winds the whole rope; M = 40.25 does not: the drum reverses, the rope
    stalls and runs off (docs/model.md, Fig. 13-14)."""
    wind, fail = run("ex4-40.254", method), run("ex4-40.25", method)
    assert wind.status == "fully_wound" and wind.x[-1] == pytest.approx(20.0, abs=1e-9)
    assert fail.status == "rope_unwound"
    assert [e.name for e in fail.events] == ["drum_reversed", "stalled", "rope_unwound"]
    # omega changes sign at drum_reversed while x still grows (radius growth winds rope)
    for tr in (wind, fail):
        e = tr.event("drum_reversed")
        i = np.searchsorted(tr.t, e.t)
        assert tr.omega[i - 1] > 0 > tr.omega[i]
        assert e.v > 0
    assert fail.event("stalled").t > fail.event("drum_reversed").t
    assert np.max(fail.x) < 20.0


def test_case4_runs_agree_before_they_diverge():
    """Near the threshold the runs for M = 40.25 and 40.254 coincide early on (their
    difference is the forced response to dM = 0.004, growing like cosh(k t)) and part
    later.  On t <= 5 s the difference must be the linear response computed from the
    reference: x(t; M + dM) - x(t; M), to 1e-6 relative."""
    a, b = run("ex4-40.25", "cvodes"), run("ex4-40.254", "cvodes")
    common, ia, ib = np.intersect1d(a.t, b.t, return_indices=True)
    early = common <= 5.0
    ra, rb = ref_of("ex4-40.25"), ref_of("ex4-40.254")
    d_pkg = b.x[ib][early] - a.x[ia][early]
    d_ref = rb.x(common[early]) - ra.x(common[early])
    assert np.max(np.abs(d_ref)) > 1e-4  # distinguishable...
    np.testing.assert_allclose(d_pkg, d_ref, rtol=0, atol=1e-6 * np.max(np.abs(d_ref)) + 1e-9)


# -- events that share an output interval or hide between output points ---------------------
# The first two guard the fix of commit 27ee534 (events of one output interval used to be
# taken in the order of their index, not of their time).  The last two fail as the package
# stands: crossings are detected only from guard signs on the output grid, so a guard that
# crosses zero and returns within one output interval is not seen.

def _names_times(tr):
    return [(e.name, e.t) for e in tr.events]


def _check_events(tr, ref, tol=T_EVENT):
    assert [e.name for e in tr.events] == ref.names(), _names_times(tr)
    for e, er in zip(tr.events, ref.events):
        assert abs(e.t - er[1]) <= tol, (e.name, e.t - er[1])
    assert tr.status == ref.status


@pytest.mark.parametrize("method", METHODS)
def test_stall_shortly_before_a_terminal_event_is_recorded(method):
    """ex1 from x0 = 0.1 mm, v0 = 1 cm/s with M = 40 < m g r: v crosses 0 at 6.9 ms and the
    rope is off the drum at 20.5 ms -- both inside the first output interval (50 ms).  Before
    27ee534 only rope_unwound was reported ('stalled', index 2, was never located because
    the terminal rope_unwound, index 1, of the same interval was handled first)."""
    params = {"x0": 1e-4, "v0": 0.01, "M": 40.0}
    ref = R.cached("ex1", params)
    assert ref.names() == ["stalled", "rope_unwound"]
    _check_events(simulate("ex1", params, method=method, rtol=RTOL, atol=ATOL), ref)


@pytest.mark.parametrize("method", METHODS)
def test_no_event_is_recorded_after_the_terminal_one(method):
    """ex2 winding against M = -121.7: the rope goes slack at t = 0.9145 s (v = 0.37 m/s) and
    the run ends there.  Before 27ee534 a 'stalled' at 0.9517 s was also recorded -- after the
    end of the run, found on the integrator's continuation past the terminal event."""
    params = {"x0": 40.0, "v0": 10.0, "M": -121.7}
    ref = R.cached("ex2", params)
    assert ref.names() == ["slack"]
    tr = simulate("ex2", params, method=method, rtol=RTOL, atol=ATOL)
    assert all(e.t <= tr.t[-1] for e in tr.events), _names_times(tr)
    _check_events(tr, ref)


@pytest.mark.parametrize("method", METHODS)
def test_short_excursion_past_the_ground_boundary_switches_the_mode(method):
    """ex2 from x0 = 59.999 m, v0 = 5 cm/s, M = 30: x rises above l - h = 60 m at 26 ms and
    falls back at 85 ms, within one 0.1 s output interval, so the guard has the same sign at
    both grid points and the package never switches to the hanging mode."""
    params = {"x0": 59.999, "v0": 0.05, "M": 30.0}
    ref = R.cached("ex2", params)
    assert ref.names() == ["ground_cleared", "stalled", "ground_touched", "rope_unwound"]
    _check_events(simulate("ex2", params, method=method, rtol=RTOL, atol=ATOL), ref)


@pytest.mark.parametrize("case, params", [("ex2", {"M": 30, "x0": 55, "v0": 4}), ("ex4", {"M": 40.254})],
                         ids=["ex2-up-and-back", "ex4-40.254"])
@pytest.mark.parametrize("n_points", [5, 10])
def test_events_do_not_depend_on_the_output_resolution(case, params, n_points):
    """n_points is documented as the number of output points ('events are added'); it must
    not change the physics.  With n_points = 5 (output every 10 s) the case-2 run from
    x0 = 55 m, v0 = 4 m/s misses both mode switches and so integrates the wrong equations
    (stalls at 4.20 s instead of 5.73 s, runs off at 17.13 s instead of 20.09 s).  The case-4
    run (outputs at 0, 4, 8 .. s) misses drum_reversed: omega = 0 at the start (rest), > 0
    until 3.87 s, < 0 at t = 4 s, so the first interval shows no sign change."""
    # default tolerances (rtol 1e-10): at rtol 1e-12 a failed stretch is retried shorter,
    # which happens to refine the grid and hide the problem; event times as in
    # test_simulate (1e-7 s; case 4 with its cosh growth)
    ref = R.cached(case, params)
    tr = simulate(case, params, n_points=n_points)
    tol = max(time_tolerance(case, params, e, rtol=1e-10) for e in ref.events)
    _check_events(tr, ref, tol)


def test_hermite_guess_is_the_first_root_of_the_cubic():
    """With several roots of the interpolant in one grid interval, the first guess is the
    earliest one (an event is the first crossing), for random cubics with three roots."""
    from winchocp.simulation.events import hermite_root
    rng = np.random.default_rng(3)
    for _ in range(500):
        r = np.sort(rng.uniform(0.0, 1.0, 3))
        t0, dt = rng.uniform(-5, 5), rng.uniform(0.01, 2.0)
        h = lambda s: (s - r[0]) * (s - r[1]) * (s - r[2])  # noqa: E731  (h(0) < 0 < h(1))
        dh = lambda s: (s - r[1]) * (s - r[2]) + (s - r[0]) * (s - r[2]) + (s - r[0]) * (s - r[1])  # noqa: E731
        guess = hermite_root([t0], [t0 + dt], [h(0.0)], [h(1.0)], [dh(0.0) / dt], [dh(1.0) / dt])[0]
        assert guess == pytest.approx(t0 + r[0] * dt, abs=1e-9 * dt + 1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_a_rope_resting_fully_wound_is_no_event(method):
    """Case 4 fully wound at rest with M = 0: S = ms (g + a) = 0 and a = M / J = 0, so x stays
    at l.  Round-off speeds of 1e-16 m/s used to end the run with fully_wound at the first
    grid point (0.05 s with IDAS, 0.033 s with CVODES; an independent audit); cases 1-3 ran
    to t_end.  A positive torque still winds past l at once."""
    tr = simulate("ex4", {"x0": 20.0, "M": 0.0}, method=method)
    assert tr.status == "t_end" and tr.events == ()  # (IDAS's round-off speeds made a 'stall')
    tol = 10 * (1e-12 + 1e-10 * 20.0)  # the integration tolerance of x (default rtol, atol)
    assert np.max(np.abs(tr.x - 20.0)) < tol and np.max(np.abs(tr.v)) < tol
    tr = simulate("ex4", {"x0": 20.0, "M": 5.0}, method=method)
    assert tr.status == "fully_wound" and tr.t_final == 0.0
    # from rest at x = 0 with M = m g r0 = 19.62 N m, a = 0 at t = 0 but the radius r0 + alpha t
    # grows the gravity torque at once: the rope runs off at t = 0+ (x = -1.3e-4 m by 0.05 s).
    # v = a = 0 there made the rest rule drop it, and the run ended slack at x = -14.8 m
    # (found by a review)
    tr = simulate("ex4", {"x0": 0.0, "M": 19.62}, method=method)
    assert tr.status == "rope_unwound" and tr.t_final < 1e-6 and tr.x.min() > -1e-9
    # a crossing in the last nanosecond of a run is still one (the rule's horizon is the
    # case's span, not what is left of the run: it once ended this run with t_end)
    t_wound = R.case1_wound_time()
    tr = simulate("ex1", method=method, t_end=t_wound + 1e-9)
    assert tr.status == "fully_wound" and tr.t_final == pytest.approx(t_wound, abs=1e-7)


def test_root_location_does_not_creep_on_a_curved_guard():
    """A guard far from linear on its bracket (a dip of -4e-9 next to a rise to 1e-4): Newton
    leaves the bracket and the secant creeps from its low end; bisection takes over, and the
    root is found, not left at the bracket's end after the last iteration."""
    from winchocp.simulation.events import locate
    root = 0.003
    h = lambda t: (t - root) * t * t  # noqa: E731
    dh = lambda t: 3 * t * t - 2 * root * t  # noqa: E731
    calls = []

    def evaluate(idx, t):
        calls.append(t.copy())
        return h(t), dh(t), [("point", float(v)) for v in t]

    t_lo, t_hi = np.array([0.002]), np.array([0.05])
    t, payload, delta, failed = locate(evaluate, t_lo, t_hi, h(t_lo), h(t_hi), dh(t_lo), dh(t_hi),
                                       [None], np.array([1e-13]))
    assert not failed[0] and payload[0] is not None
    assert t[0] == pytest.approx(root, abs=1e-12)
    assert len(calls) <= 40


def test_an_unfinished_root_search_is_a_failure():
    """Out of iterations, the bracket's far end is no crossing time: the search failed."""
    from winchocp.simulation.events import locate
    evaluate = lambda idx, t: (np.sin(50.0 * t) - 0.5, np.zeros_like(t), [None] * t.size)  # noqa: E731
    *_, failed = locate(evaluate, np.array([0.0]), np.array([0.02]), np.array([-0.5]),
                        np.array([np.sin(1.0) - 0.5]), np.array([0.0]), np.array([0.0]), [None],
                        np.array([1e-13]), maxiter=3)
    assert failed[0]


@pytest.mark.parametrize("method", METHODS)
def test_a_long_t_end_keeps_the_output_grid_and_the_events(method):
    """The output grid is laid per span of the case's default t_end, not spread over t_end:
    before, ex1 with t_end = 1000 s returned 5 points for its 9.9 s run, and ex4 with r0 =
    0.01 m just above its threshold torque (t_end = 400 s, outputs 1 s apart) ran past x = l
    to x = 5697 m with status t_end: a hidden-excursion candidate of 'slack' in the first
    output interval, not confirmed, hid the later sign change of 'fully_wound'."""
    tr = simulate("ex1", method=method, t_end=1000.0)
    assert tr.status == "fully_wound"
    assert tr.t_final == pytest.approx(R.case1_wound_time(), abs=1e-7)
    assert tr.t.size >= 190  # ~400 points per 20 s, as with the default t_end
    params = {"r0": 0.01, "M": 13.8437951475 * 1.001}
    ref = R.cached("ex4", params, t_end=400.0)
    assert ref.names() == ["drum_reversed", "fully_wound"]
    tr = simulate("ex4", params, method=method, t_end=400.0, rtol=RTOL, atol=ATOL)
    assert tr.x.max() <= 20.0 + 1e-9
    tol = max(time_tolerance("ex4", params, e) for e in ref.events)
    _check_events(tr, ref, tol)


def test_a_crossing_is_located_past_an_unconfirmed_hidden_excursion():
    """The stretch is cut at the first sign change of a stopping event; a hidden excursion
    (hint s, to be confirmed by integration) before it must not end the search."""
    from types import SimpleNamespace
    from winchocp.simulation.stretch_events import _stop_column
    events = [SimpleNamespace(action=a) for a in ("terminal", "continue", "terminal")]
    hits = [(0, 0, 0.3), (2, 1, None), (14, 2, None)]  # slack hint, drum_reversed, fully_wound
    assert _stop_column(hits, events, 400) == 14
    assert _stop_column([(0, 0, 0.3)], events, 400) == 400
    assert _stop_column([(3, 0, None), (14, 2, None)], events, 400) == 3


@pytest.mark.parametrize("t_end", [1e-13, 1e-300])
def test_a_tiny_t_end_is_a_tiny_run(t_end):
    """t_end below the 1e-12 s snapping of torque breaks recursed without end (RecursionError);
    at 1e-300 s x stays exactly 0 and that was taken for 'rope_unwound'."""
    tr = simulate("ex1", t_end=t_end)
    assert tr.status == "t_end" and tr.t_final == t_end and tr.events == ()
    c, _ = R.case1_constants()  # x = c t^2 / 2 ~ 1e-28 m: far below atol (1e-12), its bound
    assert 0.0 <= tr.x[-1] <= 0.5 * c * t_end**2 + 1e-12


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("params, torque", [({"x0": 60.0}, ([0.0, 5.0], [20.0])),
                                            ({"x0": 60.0, "M": -100.0}, ([0.0, 5.0], [55.0]))],
                         ids=["down", "up"])
def test_start_on_the_ground_boundary_takes_the_schedules_torque(method, params, torque):
    """ex2 from rest at x0 = l - h with a torque schedule: the phase is the one the motion
    starts in under the schedule's first torque.  The M of params (60 N m by default) was
    used instead: x(5) = 38.39 m instead of 43.48 m (found by an independent fuzz)."""
    ref = R.cached("ex2", params, torque=torque)
    tr = simulate("ex2", params, torque=torque, method=method, rtol=RTOL, atol=ATOL)
    assert tr.status == "t_end"
    assert tr.x[-1] == pytest.approx(float(ref.x(5.0)[0]), abs=1e-7)
    assert [e.name for e in tr.events] == []  # the reference's switch at t = 0 is its start


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("t1", [1e-9, 1e-7])
def test_no_mode_chatter_at_a_torque_step_on_the_ground_boundary(method, t1):
    """ex2 from rest at x0 = l - h, the paper's unwinding run with its constant torque split
    at t1: x - (l - h) stays 0 to the last bit for a while, and that flat guard was taken for
    thousands of ground_touched/ground_cleared switches (4602 at t1 = 1e-7)."""
    params = {"x0": 60.0, "M": 30.0}
    ref = R.cached("ex2", params)
    tr = simulate("ex2", params, torque=([0.0, t1, 15.0], [30.0, 30.0]), method=method)
    assert [e.name for e in tr.events] == ["rope_unwound"]
    assert tr.t_final == pytest.approx(ref.t_final, abs=1e-7)


@pytest.mark.parametrize("case, before", [("ex1", 60.0), ("ex2", 80.0), ("ex3", 60.0), ("ex4", 60.0)])
def test_a_torque_step_that_slackens_the_rope_ends_the_run_there(case, before):
    """A step of the torque to -500 N m at t = 1 s makes S/ms negative at once (checked
    by hand from the reference state there): the run ends with 'slack' at the step.  It went
    on with S/ms near -78 N/kg, unnoticed, because the guard was already past zero at the
    start of the next stretch."""
    torque = ([0.0, 1.0, 3.0], [before, -500.0])
    ref = R.cached(case, {}, torque=([0.0, 1.0], [before]), t_end=1.0)
    y = ref.y(1.0)
    taut = R.reference_outputs(ref, [1.0], y[0], y[1], ref.mode(1.0), M=-500.0)["taut"]
    assert taut[0] < -10.0
    for method in METHODS:
        tr = simulate(case, {}, torque=torque, method=method)
        assert tr.status == "slack" and [e.name for e in tr.events] == ["slack"]
        assert tr.t_final == 1.0 and tr.x[-1] == pytest.approx(float(y[0][0]), abs=1e-7)


def test_one_stopping_event_when_two_happen_at_once():
    """At x0 = 0, paying out with a rope slack from the start, rope_unwound and slack both
    hold at t = 0; the run reports the first stopping event only (it listed both)."""
    params = {"M": -72.7083, "l": 51.5387, "m": 45.6771, "Mb": 7.7238, "r": 0.2604}
    ref = R.cached("ex1", params, t_end=1e-3)
    out = R.reference_outputs(ref, [0.0], [0.0], [0.0], [0])
    assert out["taut"][0] < 0 and out["a"][0] < 0  # slack, and running off at once
    for method in METHODS:
        tr = simulate("ex1", params, method=method)
        assert tr.status == "rope_unwound" and [e.name for e in tr.events] == ["rope_unwound"]
        assert tr.t_final == 0.0


@pytest.mark.parametrize("method", METHODS)
def test_a_graze_at_the_default_tolerance(method):
    """The graze-ex3 scenario at the default rtol 1e-10: the return to x = 0 is within the
    integration tolerance of a tangency, so it is a bounce (IDAS and the reference agree);
    a clear run-off (v = -8.3 m/s at x = 0, rope_unwound-paper) is still one."""
    case, params, names, status = SCENARIOS["graze-ex3"]
    tr = simulate(case, params, method=method)
    assert [e.name for e in tr.events] == names and tr.status == status
    assert simulate("ex2", {"M": 30, "x0": 60, "flux": "paper"}, method=method).status == "rope_unwound"


@pytest.mark.parametrize("method", METHODS)
def test_rest_at_x0_0_just_above_the_static_torque_in_case4(method):
    """M = ms g r0 (1 + 1e-6) from rest at x = 0: the radius grows, the gravity torque with
    it, and the rope rises ~1e-24 m before it runs off (~0.35 us; x is then far below atol).
    The start, at rest with a > 0, was taken for a graze and dropped: x ran to -14.8 m."""
    M = 0.1 * 20 * 9.81 * (1 + 1e-6)
    tr = simulate("ex4", {"M": M}, method=method)
    assert tr.status == "rope_unwound" and tr.t_final < 0.01
    assert tr.x.min() > -1e-9


def test_a_very_long_t_end_costs_stretches_in_log_of_its_length():
    """t_end = 1e6 s (the bisection benchmark's crawl just above the static torque of case
    2): stretches after the first double with the run's length, so the run takes tens of
    integrator calls, not 25,000 stretches of 40 s (the bisection took 46 s for 34 runs)."""
    tr = simulate("ex2", {"M": 49.05 * (1 + 1e-9)}, method="cvodes", t_end=1e6)
    assert tr.status == "fully_wound"
    assert tr.stats.integrator_calls <= 100 and tr.t.size <= 10_000
