"""winchocp.simulate against the independent scipy reference (tests/reference.py).

Tolerances.  The package runs at rtol = 1e-10; the reference at 1e-12 (DOP853), so the
difference is the package's global error, compared pointwise on the package's output grid
(reference interpolated with its dense output):

- x:  tol_x = 300 rtol l  (cases 1-3).  The solver controls local errors relative to
  |x| <= l, but while winding these cases are saddles (x grows like cosh(k t)) and every
  step's error grows as fast as the solution itself, so the global error is ~ sqrt(N)..N
  rtol l for N = 200-800 steps.  Measured (IDAS and CVODES, rtol 1e-9..1e-11, errors
  proportional to rtol): 40-160 rtol l, the largest at the end of the case-3 runs.  300
  keeps a factor ~2 above the worst case.
- v:  tol_v = tol_x / 1 s;
- S:  tol_S = |dS/dx| tol_x + |dS/dv| tol_v  (S is a function of the state; first-order
  propagation with the derivatives of the hand-written S at the reference state);
- event times: guard error / guard rate (reference.event_time_tolerance);
- case 4: tol_x = 100 rtol l cosh(k t).  Case 4 is a linear ODE (the
  Coriolis terms of the paper's J cancel exactly, see reference.case4_k), so any state error
  made at time s grows by exactly cosh(k (t - s)) (x) and k sinh / cosh (v), k^2 = rho g /
  (Mb + m): at M = 40.254 the run ends at t = 18.8 s where cosh(k t) = 2.4e4.  That is the
  perturbation estimate the brief asks for; near the threshold M = 40.25 the runs for
  different M diverge for the same reason.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import reference as R
from winchocp import IntegrationError, ParameterError, simulate, simulate_many

RTOL = 1e-10
FACTOR = 100.0  # case 4, on top of the cosh(k t) growth
FACTOR_123 = 300.0
METHODS = ("idas", "cvodes")

CASES = [
    ("ex1", {"differentiate_inertia": False}),
    ("ex1", {"differentiate_inertia": True}),
    ("ex2", {"flux": "paper"}),                                 # winding from x0 = 0, M = 60
    ("ex2", {"flux": "pickup"}),
    ("ex2", {"flux": "paper", "M": 30, "x0": 60}),              # unwinding from x0 = l - h
    ("ex2", {"flux": "pickup", "M": 30, "x0": 60}),
    ("ex2", {"flux": "paper", "M": 30, "x0": 55, "v0": 4}),     # up through l - h and back
    ("ex2", {"flux": "pickup", "M": 30, "x0": 55, "v0": 4}),
] + [
    ("ex3", {"bending": b, "inertia": i, "gr": gr, "kinematics": k})
    for k in ("paper", "exact") for b in (True, False) for i in ("paper", "paper-components", "annulus")
    for gr in (0.02, 0.044) if k == "paper" or not b   # exact: the validated variant, no Mg
] + [
    ("ex4", {"M": 40.254}),
    ("ex4", {"M": 40.25}),
]


def _id(case):
    return case[0] + "-" + "-".join(f"{k}={v}" for k, v in case[1].items())


def tolerances(case, params, t, rtol=RTOL):
    """(tol_x, tol_v) arrays at times t (see the module docstring)."""
    l = {**R.DEFAULTS[case], **params}["l"]
    t = np.asarray(t, float)
    if case == "ex4":
        tol_x = FACTOR * rtol * l * np.cosh(R.case4_k() * t)
    else:
        tol_x = FACTOR_123 * rtol * l * np.ones_like(t)
    return tol_x, tol_x * 1.0  # tol_v = tol_x / (1 s)


_RUNS: dict = {}


def run(case, params, method, **kw):
    key = (case, tuple(sorted(params.items())), method, tuple(sorted(kw.items())))
    if key not in _RUNS:
        _RUNS[key] = simulate(case, params, method=method, **kw)
    return _RUNS[key]


def check_against_reference(tr, ref, case, params, rtol=RTOL):
    """Status, events, states, S and event times of a trajectory vs the reference."""
    assert tr.status == ref.status, tr.message
    assert [e.name for e in tr.events] == ref.names()
    tol_x, tol_v = tolerances(case, params, tr.t, rtol)
    ex, ev, eS = R.state_errors(tr, ref)
    y = ref.y(tr.t)
    dSdx, dSdv = R.tension_sensitivity(ref, tr.t, y[0], y[1], tr.mode,
                                       ref.torque(np.maximum(tr.t - 1e-9, 0)))
    tol_S = dSdx * tol_x + dSdv * tol_v + 1e-12 * np.abs(tr.S)
    assert np.all(ex <= tol_x), f"x error {ex.max():.2e} (tol {tol_x[np.argmax(ex)]:.1e})"
    assert np.all(ev <= tol_v), f"v error {ev.max():.2e}"
    assert np.all(eS <= tol_S), f"S error {eS.max():.2e} at t = {tr.t[np.argmax(eS / tol_S)]}"
    for e, er in zip(tr.events, ref.events):
        tx, tv = tolerances(case, params, er[1], rtol)
        tol_t = R.event_time_tolerance(ref, er, float(tx), float(tv))
        assert abs(e.t - er[1]) <= tol_t, (e.name, e.t - er[1], tol_t)
        assert abs(e.x - er[2]) <= tx + abs(er[3]) * tol_t
        assert abs(e.v - er[3]) <= tv + abs(ref.a(er[1] - 1e-9)[0]) * tol_t + 1e-12
    if ref.status != "t_end":
        assert tr.t[-1] == tr.events[-1].t
    else:
        assert tr.t[-1] == pytest.approx(ref.t_final, abs=1e-12)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case", CASES, ids=_id)
def test_matches_reference(case, method):
    name, params = case
    ref = R.cached(name, params)
    tr = run(name, params, method)
    check_against_reference(tr, ref, name, params)
    # S is recomputed from the algebraic equation at the output points, so this residual is
    # round-off by construction (the real check of S is the comparison above).  IDAS's own
    # interpolated S is not error-controlled (suppress_algebraic) and is not asserted on.
    assert tr.max_alg_residual < 1e-12  # docs: about 1e-13 N; measured up to 3.4e-13
    if method == "cvodes":
        assert tr.stats.interpolated_alg_residual == 0.0


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_idas_agrees_with_cvodes(case):
    """Both forms of the same DAE on their common output times (identical grids up to the
    first restart at a mode switch); each is within tol of the truth, so 2 tol between them."""
    name, params = case
    a, b = run(name, params, "idas"), run(name, params, "cvodes")
    assert a.status == b.status
    assert [e.name for e in a.events] == [e.name for e in b.events]
    common, ia, ib = np.intersect1d(a.t, b.t, return_indices=True)
    # (case 2 restarts the grid at ground_cleared, t = 1.6 s for x0 = 55: few common points)
    assert common.size >= 10
    tol_x, tol_v = tolerances(name, params, common)
    assert np.all(np.abs(a.x[ia] - b.x[ib]) <= 2 * tol_x)
    assert np.all(np.abs(a.v[ia] - b.v[ib]) <= 2 * tol_v)
    ref = R.cached(name, params)
    for ea, eb, er in zip(a.events, b.events, ref.events):
        tx, tv = tolerances(name, params, er[1])
        assert abs(ea.t - eb.t) <= 2 * R.event_time_tolerance(ref, er, float(tx), float(tv))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case", CASES, ids=_id)
def test_outputs_are_the_hand_written_functions_of_the_state(case, method):
    """a, S, S/ms, omega, r, ms, mb at the trajectory's own states: pure algebra, so they
    must agree to round-off (1e-11 relative) with the formulas of docs/model.md."""
    name, params = case
    tr = run(name, params, method)
    ref = R.cached(name, params)
    out = R.reference_outputs(ref, tr.t, tr.x, tr.v, tr.mode, ref.torque(np.maximum(tr.t - 1e-9, 0)))
    for key in ("a", "S", "taut", "omega", "r", "ms", "mb"):
        got = getattr(tr, key)
        scale = 1.0 + np.max(np.abs(out[key]))
        np.testing.assert_allclose(got, out[key], rtol=0, atol=1e-11 * scale, err_msg=key)
    np.testing.assert_allclose(tr.extra["power"], ref.torque(np.maximum(tr.t - 1e-9, 0)) * out["omega"],
                               rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case, params, expected", [
    # case 1 at rest, x0 = 0: a0 = (M/r - m g)/(m + Mb/2) = (197 - 196.2)/25
    ("ex1", {}, 20 * ((49.25 / 0.25 - 20 * 9.81) / 25 + 9.81)),
    # case 1, mistaken inertia, x0 = 5, v0 = 2: ms = 15, drag rho r v^2 = 1
    ("ex1", {"differentiate_inertia": True, "x0": 5, "v0": 2},
     15 * ((49.25 - 0.25 * 15 * 9.81 - 0.25 * 4) / (25 * 0.25) + 9.81)),
    # case 2 on the ground, x0 = 10, v0 = 2: ms = rho h = 20, f = v^2/h = 0.2,
    # (Mb/2 + mb + ms) r a = M - r ms (g + f) with mb = 10
    ("ex2", {"x0": 10, "v0": 2},
     20 * ((60 - 0.25 * 20 * (9.81 + 0.2)) / (35 * 0.25) + 9.81 + 0.2)),
    # unwinding (v0 = -2) with flux = paper: f = -v^2/h = -0.2; pickup: f = 0
    ("ex2", {"x0": 10, "v0": -2, "flux": "paper"},
     20 * ((60 - 0.25 * 20 * (9.81 - 0.2)) / (35 * 0.25) + 9.81 - 0.2)),
    ("ex2", {"x0": 10, "v0": -2, "flux": "pickup"},
     20 * ((60 - 0.25 * 20 * 9.81) / (35 * 0.25) + 9.81)),
    # case 2 hanging phase, x0 = 70: ms = 10, (Mb/2 + m) r a = M - r ms g
    ("ex2", {"x0": 70, "v0": 1}, 10 * ((60 / 0.25 - 10 * 9.81) / 85 + 9.81)),
])
def test_consistent_initial_tension(case, params, expected, method):
    """S(0) = ms(x0) (a0 + g + f0), computed by hand for the data above."""
    tr = run(case, params, method)
    assert tr.S[0] == pytest.approx(expected, rel=1e-13)
    assert tr.t[0] == 0 and tr.x[0] == params.get("x0", 0) and tr.v[0] == params.get("v0", 0)


#: the paper's options of case 3 (eq. 3.24 as printed, eps = a/r)
PAPER3 = R.PAPER_OPTIONS["ex3"]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case, params", [
    ("ex3", {"x0": 5.0, "v0": 1.5, **PAPER3}), ("ex3", {"x0": 5.0, "v0": 1.5, **PAPER3, "bending": False}),
    ("ex3", {"x0": 5.0, "v0": 1.5, **PAPER3, "inertia": "annulus", "gr": 0.044}),
    ("ex4", {"x0": 3.0, "v0": 1.0}), ("ex4", {"x0": 3.0, "v0": -1.0, "alpha": 0.3}),
])
def test_consistent_initial_tension_cases_3_4(case, params, method):
    """Case 3 (r'' contains a and v^2; the paper's eq. 3.24-3.25) and case 4 (omega,
    Coriolis terms), by hand."""
    p = {**R.DEFAULTS[case], **params}
    x, v, M, g, m, l, Mb = p["x0"], p["v0"], p["M"], p["g"], p["m"], p["l"], p["Mb"]
    ms, mb = m * (1 - x / l), m * x / l
    if case == "ex3":
        r0, gr = p["r0"], p["gr"]
        r = math.sqrt(gr * x / math.pi + r0**2)
        rx, rxx = gr / (2 * math.pi * r), -gr**2 / (4 * math.pi**2 * r**3)
        J = {"paper": (Mb * r**2 + mb * (r**2 - r0**2)) / 2,
             "annulus": Mb * r0**2 / 2 + mb * (r**2 + r0**2) / 2}[params.get("inertia", "paper")]
        b = ms * (l - x) / 2 if params.get("bending", True) else 0.0
        a = (M - r * ms * g - b * rxx * v**2) / (J / r + b * rx + r * ms)
    else:
        # with J = (Mb + mb) r^2 the Coriolis terms cancel: (Mb + mb) r a = M - r S
        r = p["r0"]
        a = (M / r - ms * g) / (Mb + mb + ms)
    tr = run(case, params, method)
    assert tr.S[0] == pytest.approx(ms * (a + g), rel=1e-12)
    assert tr.a[0] == pytest.approx(a, rel=1e-12, abs=1e-12)


# -- case 1 closed form ---------------------------------------------------------------------
def test_reference_reproduces_case1_closed_form():
    """Sanity check of the reference itself (DOP853 at rtol 1e-12)."""
    ref = R.cached("ex1", {"differentiate_inertia": False})
    t = np.linspace(0, ref.t_final, 501)
    np.testing.assert_allclose(ref.x(t), R.case1_x(t), rtol=0, atol=1e-10)
    assert abs(ref.t_final - R.case1_wound_time()) < 1e-11


@pytest.mark.parametrize("method", METHODS)
def test_case1_closed_form(method):
    """x(t) = (c/k^2)(cosh kt - 1) and T = acosh(1 + l k^2/c)/k at rtol 1e-12: states to
    100 rtol l = 2e-9 m, the fully_wound time to better than 1e-9 s."""
    tr = simulate("ex1", method=method, rtol=1e-12, atol=1e-14)
    assert tr.status == "fully_wound"
    np.testing.assert_allclose(tr.x, R.case1_x(tr.t), rtol=0, atol=2e-9)
    np.testing.assert_allclose(tr.v, R.case1_v(tr.t), rtol=0, atol=2e-9)
    T = R.case1_wound_time()
    assert abs(tr.t[-1] - T) < 1e-9
    assert abs(tr.event("fully_wound").t - T) < 1e-9
    assert tr.event("fully_wound").x == pytest.approx(20.0, abs=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_case1_static_threshold(method):
    """m g r = 49.05 N m: just below it the rope cannot be lifted (rope_unwound at t = 0),
    just above it the whole rope is wound, at the closed-form time."""
    below = simulate("ex1", {"M": 49.04}, method=method)
    assert below.status == "rope_unwound"
    assert below.t[-1] == 0.0 and [(e.name, e.t) for e in below.events] == [("rope_unwound", 0.0)]
    assert np.all(below.x == 0.0)
    above = simulate("ex1", {"M": 49.06}, method=method)
    assert above.status == "fully_wound"
    T = R.case1_wound_time(M=49.06)  # 14.67 s
    # tol: 100 rtol l / v(T) with v(T) = 12.5 m/s -> 1.6e-8 s
    assert abs(above.t[-1] - T) < 100 * RTOL * 20 / R.case1_v(T, M=49.06)


# -- torque schedules -----------------------------------------------------------------------
SCHEDULES = [
    ("ex1", {}, ([0.0, 2.0, 5.0, 9.0], [60.0, 45.0, 52.0]), None),
    ("ex1", {}, ([0.0, 2.0, 5.0], [60.0, 45.0]), 12.0),            # last value held to t_end
    ("ex2", {}, ([0.0, 4.0, 8.0, 30.0], [70.0, 52.0, 64.0]), None),  # crosses the mode switch
    ("ex3", {"gr": 0.044}, ([0.0, 3.0, 7.0, 15.0], [55.0, 48.0, 51.0]), None),
    ("ex4", {}, ([0.0, 1.5, 6.0, 14.0], [45.0, 38.0, 42.0]), None),
]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case, params, torque, t_end", SCHEDULES,
                         ids=[f"{s[0]}-{len(s[2][1])}seg" + ("-held" if s[3] else "") for s in SCHEDULES])
def test_torque_schedule(case, params, torque, t_end, method):
    """Piecewise-constant torque vs the reference integrated segment by segment."""
    tr = simulate(case, params, method=method, torque=torque, t_end=t_end)
    ref = R.cached(case, params, t_end=t_end, torque=torque)
    check_against_reference(tr, ref, case, params)
    assert tr.params["M"] is None
    expected_end = torque[0][-1] if t_end is None else t_end
    if ref.status == "t_end":
        assert tr.t[-1] == pytest.approx(expected_end, abs=1e-12)
    # output points exist at every break inside the run (stretches are cut there)
    for b in torque[0][1:-1]:
        if b < tr.t[-1]:
            assert np.min(np.abs(tr.t - b)) < 1e-12


def test_torque_schedule_equals_constant_torque():
    """A schedule with one value everywhere reproduces the constant-torque run exactly-ish."""
    a = simulate("ex1", {"M": 50.0})
    b = simulate("ex1", torque=([0.0, 3.0, 7.0, 20.0], [50.0, 50.0, 50.0]))
    assert b.status == a.status == "fully_wound"
    assert abs(a.t[-1] - b.t[-1]) < 1e-8


# -- simulate_many --------------------------------------------------------------------------
def _same(a, b, tol=1e-12):
    assert a.status == b.status and a.options == b.options
    assert a.t.shape == b.t.shape
    for k in ("t", "x", "v", "S", "omega", "a"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=tol, atol=tol, err_msg=k)
    assert [(e.name) for e in a.events] == [(e.name) for e in b.events]
    for ea, eb in zip(a.events, b.events):
        assert ea.t == pytest.approx(eb.t, rel=tol, abs=tol)


@pytest.mark.parametrize("method", METHODS)
def test_simulate_many_equals_single_runs(method):
    sets = [
        {"M": 50.0},
        {"differentiate_inertia": True},
        {"M": 49.04},                                   # rope_unwound at t = 0
        {"M": 49.6, "differentiate_inertia": True},
        {},
        {"x0": 10.0, "v0": -5.0, "M": -20.0},           # slack
        {"differentiate_inertia": False, "M": 55.0},
    ]
    many = simulate_many("ex1", sets, method=method)
    assert len(many) == len(sets)
    for params, tr in zip(sets, many):
        single = simulate("ex1", params, method=method)
        _same(tr, single)
        assert tr.options["differentiate_inertia"] == params.get("differentiate_inertia", False)
        assert tr.params["M"] == params.get("M", 49.25)


def test_simulate_many_case4_and_case2_modes():
    sets4 = [{"M": 40.25}, {"M": 40.254}, {"M": 41.0, "alpha": 0.05}]
    for params, tr in zip(sets4, simulate_many("ex4", sets4)):
        _same(tr, simulate("ex4", params))
    sets2 = [{"flux": "pickup", "M": 30, "x0": 60}, {}, {"M": 30, "x0": 60, "flux": "paper"},
             {"flux": "paper"}, {"M": 30, "x0": 55, "v0": 4}]
    many = simulate_many("ex2", sets2, method="cvodes")
    for params, tr in zip(sets2, many):
        _same(tr, simulate("ex2", params, method="cvodes"))
    assert [tr.options["flux"] for tr in many] == ["pickup", "pickup", "paper", "paper", "pickup"]


@pytest.mark.parametrize("method", METHODS)
def test_simulate_many_returns_failures_as_data(method):
    """A run whose integrator fails comes back with status 'failed' among good ones, which
    are unaffected.  M = 1e300 N m is accepted (any finite torque) but overflows the state
    at once: a real, if extreme, integrator failure."""
    sets = [{}, {"M": 1e300}, {"M": 50.0}]
    many = simulate_many("ex1", sets, method=method)
    assert [tr.status for tr in many] == ["fully_wound", "failed", "fully_wound"]
    bad = many[1]
    assert not bad.success and bad.t[0] == 0.0 and bad.t[-1] == 0.0
    assert bad.message.startswith(f"{method.upper()} failed at t = 0 s")
    for params, tr in zip((sets[0], sets[2]), (many[0], many[2])):
        _same(tr, simulate("ex1", params, method=method))
    with pytest.raises(IntegrationError) as info:
        simulate("ex1", {"M": 1e300}, method=method)
    assert info.value.t == 0.0 and info.value.result.status == "failed"


def test_simulate_many_empty_and_bad_input():
    assert simulate_many("ex1", []) == []
    with pytest.raises(ParameterError):
        simulate_many("ex1", {"M": 50.0})
    with pytest.raises(ParameterError):
        simulate_many("ex1", [{}, {"M": "x"}])


def test_simulate_many_on_worker_processes_equals_serial():
    """workers=2 splits the batch over two processes (>= 32 runs each); the results are the
    serial ones, in order, failures included; a map-like callable is used as given.  Run by
    run (lockstep) they are the same to the last bit; stacked, each share is a stack of its
    own, whose common step sequence differs within the tolerance."""
    rng = np.random.default_rng(7)
    sets = [{"M": float(M), "m": float(m)} for M, m in zip(rng.uniform(45, 70, 70), rng.uniform(15, 25, 70))]
    sets[5] = {"M": 1e300}  # an integrator failure, returned as data
    serial = simulate_many("ex1", sets, method="cvodes", engine="lockstep")
    for workers in (2, -1, map):
        parallel = simulate_many("ex1", sets, method="cvodes", workers=workers, engine="lockstep")
        assert len(parallel) == len(sets)
        for a, b in zip(serial, parallel):
            _same(a, b, tol=0.0)
    assert parallel[5].status == "failed"
    stacked = simulate_many("ex1", sets, method="cvodes", workers=2)
    for a, b in zip(serial, stacked):
        assert a.status == b.status and [e.name for e in a.events] == [e.name for e in b.events]
        assert all(abs(ea.t - eb.t) < 1e-8 for ea, eb in zip(a.events, b.events))


@pytest.mark.parametrize("bad", [0, -2, 1.5, "2", True])
def test_simulate_many_rejects_bad_worker_counts(bad):
    with pytest.raises(ParameterError, match="workers"):
        simulate_many("ex1", [{}], workers=bad)


# -- integrator failures --------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_integration_error_carries_partial_result(method):
    """A rope of l = 1e-300 m (rho = m / l overflows) makes the equations fail at once: IDAS
    in its initialisation, CVODES in the event location (which had reported fully_wound
    with x = inf and v = NaN; found by an audit)."""
    with pytest.raises(IntegrationError) as info:
        simulate("ex1", {"l": 1e-300}, method=method)
    err = info.value
    assert err.t == 0.0
    assert err.result is not None and err.result.status == "failed"
    assert err.result.t[0] == 0.0 and err.result.t[-1] == err.t
    assert method.upper() in str(err)
    tr = simulate("ex1", {"l": 1e-300}, method=method, raise_on_failure=False)
    assert tr.status == "failed" and not tr.success
    assert np.all(np.isfinite(tr.x)) and np.all(np.isfinite(tr.v))


def test_packed_trajectories_round_trip():
    """What a worker sends back (a few concatenated arrays) unpacks to equal Trajectories."""
    from winchocp.results.trajectory import pack_trajectories, unpack_trajectories
    runs = simulate_many("ex2", [{}, {"M": 30, "x0": 60}, {"M": 1e300}], method="cvodes")
    back = unpack_trajectories(pack_trajectories(runs))
    for a, b in zip(runs, back):
        _same(a, b, tol=0.0)
        assert a.report() == b.report() and sorted(a.extra) == sorted(b.extra)
        for k in a.extra:
            np.testing.assert_array_equal(a.extra[k], b.extra[k])
        np.testing.assert_array_equal(a.mode, b.mode)
    assert unpack_trajectories(pack_trajectories([])) == []


def test_simulate_many_takes_an_iterator():
    sets = [{"M": 50.0 + k} for k in range(70)]
    expected = [tr.t_final for tr in simulate_many("ex1", sets, method="cvodes", engine="lockstep")]
    for workers in (1, 2):
        got = simulate_many("ex1", iter(sets), method="cvodes", engine="lockstep", workers=workers)
        assert [tr.t_final for tr in got] == expected


def test_overflowing_equations_fail_at_once_with_idas():
    """g = 1e150 makes S ~ 1e151 N: IDACalcIC was seen never to return on such input, so
    IDAS is not called and the run fails with the reason."""
    tr = simulate("ex1", {"g": 1e150}, method="idas", raise_on_failure=False)
    assert tr.status == "failed" and "overflows" in tr.message and tr.t_final == 0.0


def _child_has_fresh_sink(_) -> bool:
    from winchocp.numerics import stderr as integrators
    return integrators._STDERR_SINK is None


def test_worker_failure_messages_equal_serial():
    """Each forked worker captures SUNDIALS' messages in its own sink: one inherited from
    the parent shares its file offset, and outside pytest's own capture 20 of 43 failure
    messages came back mixed up.  Checked directly (a forked child starts without the
    parent's sink) and on the messages."""
    import multiprocessing
    from winchocp.numerics import stderr as integrators
    sets = [{"M": 1e300} if k % 3 == 0 else {"M": 50.0 + k * 0.01} for k in range(128)]
    simulate("ex1", {"M": 1e300}, method="cvodes", raise_on_failure=False)
    assert integrators._STDERR_SINK is not None
    with multiprocessing.get_context("fork").Pool(1) as pool:
        assert pool.map(_child_has_fresh_sink, [0]) == [True]
    parallel = simulate_many("ex1", sets, method="cvodes", workers=4)
    serial = simulate_many("ex1", sets, method="cvodes")
    assert sum(tr.status == "failed" for tr in serial) == 43
    assert [a.message for a in serial] == [b.message for b in parallel]


def test_worker_processes_are_reused_and_replaced_when_killed():
    """The worker pool outlives a batch; if a worker dies in between, the next batch runs
    on new workers."""
    import os
    import signal

    from winchocp.simulation import parallel
    sets = [{"M": 50.0 + k / 10} for k in range(80)]
    expected = [tr.t_final for tr in simulate_many("ex1", sets, method="cvodes", engine="lockstep")]
    assert [tr.t_final for tr in simulate_many("ex1", sets, method="cvodes", engine="lockstep", workers=2)] == expected
    pool = parallel._POOLS[2]
    assert [tr.t_final for tr in simulate_many("ex1", sets, method="cvodes", engine="lockstep", workers=2)] == expected
    assert parallel._POOLS[2] is pool  # reused
    os.kill(next(iter(pool._processes)), signal.SIGKILL)
    assert [tr.t_final for tr in simulate_many("ex1", sets, method="cvodes", engine="lockstep", workers=2)] == expected
    assert parallel._POOLS[2] is not pool
