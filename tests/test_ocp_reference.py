"""Time-optimal hoists of cases 1-4 against an independent shooting solution.

From the package's result only the arc structure is taken: the sequence of arc kinds of
``result.arcs`` (``upper``: M = +Mmax, ``lower``: M = -Mmax, ``taut``: the boundary arc
S/ms = taut_margin).  The hoist with that structure is then solved here with scipy on the
hand-written right-hand sides of ``tests/reference.py``:

- every arc is integrated with DOP853 (rtol 1e-12, atol 1e-14); a bang arc at +-Mmax with
  the case's drum equation, a ``taut`` arc with a = margin - g - f (the rope equation
  S = ms (a + g + f) at S = margin ms; margin 0: the hanging rope falls freely);
- case 2 changes mode where the rope end leaves the ground, x = l - h (a scipy event);
- a ``taut`` arc followed by a bang arc ends where the torque that holds the rope at the
  boundary (:func:`reference.taut_torque`) reaches that bang arc's bound (an event: beyond
  it the boundary arc needs more than Mmax);
- the last arc ends at rest, v = 0 (an event), so v(T) = 0 holds by construction, and the
  one free junction -- the end of the first bang arc -- is the root of x(T) - l (brentq).

A structure with more than one free junction, or with an interior (``free``) arc, would
need the costates and is not solved here.  T and every junction are compared with
``result.T``, ``result.switching_times`` and ``result.mode_switch_times``.

Minimum effort (cases 1, 3, 4 at their default T): Pontryagin's conditions for the
integral of M^2 with the hand-written dynamics, H = M^2 + lambda_x v + lambda_v a(t, x, v, M),
give M = -lambda_v (da/dM)/2 inside the bounds; with the torque at Mmax until a junction
ts (the structure the package reports) this is a two-point boundary value problem, solved
with ``scipy.integrate.solve_bvp`` (tol 1e-8) and compared with ``result.objective_value``.

Measured (relative): T and junctions of the package within 1e-10 .. 1.3e-9 of the
shooting, whose own accuracy (rtol 1e-12 against 1e-13) is 3e-13 or better; the package's
error estimate of T within a factor 1.2 of its true error.  Effort: the package (piecewise-
constant torque, objective tolerance 1e-5) 4.4e-6 .. 4.9e-6 above the BVP optimum, within
1.01x its own estimate; the BVP's J agrees with its forward re-integration to 1e-11 and, for
case 1, with the closed-form optimum of tests/test_optimize.py to 1.3e-12.
"""
from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.integrate import solve_bvp, solve_ivp
from scipy.optimize import brentq

import reference as R
from winchocp import optimize

MMAX = 80.0      # N m, the default torque bound of optimize
MARGIN = 0.0     # N/kg, the default taut_margin
BANG = {"upper": +1.0, "lower": -1.0}
RTOL, ATOL = 1e-12, 1e-14
#: relative agreement asserted for T and the junction times of the package (measured:
#: 1.0e-10 .. 1.3e-9; the package's refined structured solve has an objective tolerance
#: of 1e-7 and estimates its error at 1e-10 .. 7e-10)
TOL_TIME = 1e-8
#: relative change of the shooting references from rtol 1e-12 to 1e-13 (measured: at most
#: 2.5e-13), i.e. their accuracy, 1000x below TOL_TIME
TOL_SELF = 1e-11


# ---------------------------------------------------------------------------------------
# the reference: shooting over a given arc structure
# ---------------------------------------------------------------------------------------
def _terminal(fun, direction: float = 0.0):
    fun.terminal, fun.direction = True, direction
    return fun


def _arc_rhs(c: R.Case, kind: str, mode: int, Mmax: float, margin: float):
    """x' = v, v' = a on one arc: a from the drum equation at +-Mmax, or a = margin - g - f."""
    if kind == "taut":
        g = c.p["g"]
        return lambda t, y: [y[1], margin - g - c.flux(y[1], mode)]
    M = BANG[kind] * Mmax
    return lambda t, y: [y[1], c.accel(t, y[0], y[1], M, mode)]


def _mode_event(c: R.Case, mode: int):
    """Case 2: the rope end leaves the ground (mode 0 -> 1) or touches it (1 -> 0) at l - h."""
    if c.case != "ex2":
        return None
    edge = c.p["l"] - c.p["h"]
    return _terminal(lambda t, y: y[0] - edge, +1.0 if mode == 0 else -1.0)


def _arc_events(c: R.Case, kinds, i: int, mode: int, Mmax: float, margin: float):
    """(name, event) ending arc ``i``: rest (v = 0) for the last arc and for boundary arcs,
    the taut torque meeting the next arc's bound for a boundary arc followed by a bang arc."""
    kind, last = kinds[i], i == len(kinds) - 1
    events = []
    if last or kind == "taut":
        events.append(("rest", _terminal(lambda t, y: y[1], -1.0)))
    # far beyond x = l (where the hand-written equations continue smoothly with ms < 0 and
    # a bang arc may never come to rest) the miss is positive whatever follows: stop there
    events.append(("beyond", _terminal(lambda t, y: y[0] - 2 * c.p["l"], +1.0)))
    if kind == "taut" and not last:
        bound = BANG[kinds[i + 1]] * Mmax
        events.append(("bound", _terminal(
            lambda t, y: R.taut_torque(c, t, y[0], y[1], margin, mode) - bound)))
    return events


def _integrate_arc(c, kind, t, y, mode, t_stop, events, Mmax, margin, o, pieces, switches):
    """Integrate one arc from (t, y) in ``mode`` to ``t_stop`` or its first event, switching
    mode on the way; returns (t, y, mode, name of the event that ended it or None)."""
    while True:
        mode_ev = _mode_event(c, mode)
        evs = [f for _, f in events] + ([mode_ev] if mode_ev is not None else [])
        sol = solve_ivp(_arc_rhs(c, kind, mode, Mmax, margin), (t, t_stop), y, events=evs, **o)
        assert sol.status >= 0, sol.message
        hits = [(te[0], k, ye[0]) for k, (te, ye) in enumerate(zip(sol.t_events, sol.y_events))
                if len(te)]
        if not hits:
            pieces.append((kind, mode, t, float(sol.t[-1]), sol.sol))
            return float(sol.t[-1]), sol.y[:, -1], mode, None
        te, k, ye = min(hits, key=lambda h: h[0])
        pieces.append((kind, mode, t, float(te), sol.sol))
        t, y = float(te), ye
        if mode_ev is not None and k == len(evs) - 1:
            switches.append(t)
            mode = 1 - mode
            continue
        return t, y, mode, events[k][0]


def shoot(case: str, kinds, t_free: float, Mmax: float = MMAX, margin: float = MARGIN,
          rtol: float = RTOL, atol: float = ATOL) -> dict:
    """The hoist from rest at x0 with arc kinds ``kinds``, the first arc ending at ``t_free``:
    final time ``T``, state ``x``, ``v`` there, the kind ``junctions``, the case-2
    ``mode_switches`` and the integrated ``pieces`` (kind, mode, t0, t1, dense output)."""
    c = R.Case(case)
    o = dict(method="DOP853", rtol=rtol, atol=atol, dense_output=True)
    t, y, mode = 0.0, np.array([c.p["x0"], c.p["v0"]], float), c.initial_mode()
    pieces, junctions, switches = [], [], []
    for i, kind in enumerate(kinds):
        events = _arc_events(c, kinds, i, mode, Mmax, margin)
        t_stop = t_free if (i == 0 and len(kinds) > 1) else t + 10 * R.T_END[case]
        t, y, mode, ended = _integrate_arc(c, kind, t, y, mode, t_stop, events, Mmax, margin, o,
                                           pieces, switches)
        if ended in ("rest", "beyond"):
            break
        junctions.append(t)
    return dict(T=t, x=float(y[0]), v=float(y[1]), junctions=junctions, mode_switches=switches,
                pieces=pieces, case=c)


def _full_torque_hoist_time(case: str, Mmax: float, rtol: float, atol: float) -> float:
    """Time at which x reaches l under +Mmax from rest (a bound of the first junction)."""
    c = R.Case(case)
    t, y, mode = 0.0, np.array([c.p["x0"], c.p["v0"]], float), c.initial_mode()
    o = dict(method="DOP853", rtol=rtol, atol=atol)
    top = ("top", _terminal(lambda t, y: y[0] - c.p["l"], +1.0))
    t, y, mode, ended = _integrate_arc(c, "upper", t, y, mode, 10 * R.T_END[case], [top], Mmax,
                                       0.0, o, [], [])
    assert ended == "top"
    return t


def reference_time_optimum(case: str, kinds, Mmax: float = MMAX, margin: float = MARGIN,
                           rtol: float = RTOL, atol: float = ATOL) -> dict:
    """:func:`shoot` with the free junction solved for x(T) = l (v(T) = 0 by the rest event)."""
    kinds = list(kinds)
    free = [k for k in kinds[:-1] if k in BANG]
    if kinds[0] not in BANG or len(free) != 1:
        raise NotImplementedError(f"structure {kinds}: one free junction (first arc bang, no "
                                  "other bang arc before the last) is what shooting solves here")
    l = R.Case(case).p["l"]
    t_top = _full_torque_hoist_time(case, Mmax, rtol, atol)
    miss = lambda t1: shoot(case, kinds, t1, Mmax, margin, rtol, atol)["x"] - l  # noqa: E731
    lo, hi = 1e-2 * t_top, t_top
    assert miss(lo) < 0 < miss(hi)
    t1 = brentq(miss, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
    return shoot(case, kinds, t1, Mmax, margin, rtol, atol)


# ---------------------------------------------------------------------------------------
# cached solves (each optimize call takes ~0.2-1 s, each reference ~0.5 s)
# ---------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def package_time_optimum(case: str):
    return optimize(case, "time")


def _kinds(res) -> tuple:
    """The kind sequence of the package's arcs, consecutive arcs of one kind merged (case 2's
    mode switch inside a bang arc is an event of the shooting, not a junction)."""
    kinds = []
    for kind, *_ in res.arcs:
        if not kinds or kinds[-1] != kind:
            kinds.append(kind)
    return tuple(kinds)


@functools.lru_cache(maxsize=None)
def reference_for(case: str, rtol: float = RTOL) -> dict:
    return reference_time_optimum(case, _kinds(package_time_optimum(case)), rtol=rtol)


CASES = ["ex1", "ex2", "ex3", "ex4"]
#: the structures the package reports (checked, so that a change of structure is seen)
STRUCTURES = {"ex1": ("upper", "taut"), "ex2": ("upper", "lower"), "ex3": ("upper", "taut"),
              "ex4": ("upper", "taut", "lower")}


def _relative(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_time_optimum_matches_shooting_on_its_structure(case):
    res = package_time_optimum(case)
    assert res.status == "optimal", res.message
    assert _kinds(res) == STRUCTURES[case]
    ref = reference_for(case)
    # the shooting passes through the same (kind, mode) arcs as the package
    assert [(k, m) for k, m, t0, t1, _ in ref["pieces"] if t1 > t0] == [(a[0], a[1]) for a in res.arcs]
    assert _relative(res.T, ref["T"]) < TOL_TIME, (res.T, ref["T"])
    # the package's error estimate of T (Richardson, order 5 on doubled arc meshes) is honest
    estimate = res.history[-1]["error_estimate"]
    assert _relative(res.T, ref["T"]) < 2 * estimate + 10 * TOL_SELF, (res.T, ref["T"], estimate)
    assert len(res.switching_times) == len(ref["junctions"])
    for t_pkg, t_ref in zip(res.switching_times, ref["junctions"]):
        assert _relative(t_pkg, t_ref) < TOL_TIME, (t_pkg, t_ref)
    assert len(res.mode_switch_times) == len(ref["mode_switches"])
    for t_pkg, t_ref in zip(res.mode_switch_times, ref["mode_switches"]):
        assert _relative(t_pkg, t_ref) < TOL_TIME, (t_pkg, t_ref)


@pytest.mark.parametrize("case", CASES)
def test_shooting_reference_is_feasible_and_converged(case):
    """The reference meets the problem on its own: x(T) = l, v(T) = 0, |M| <= Mmax on the
    boundary arcs, S >= margin ms on the bang arcs; and it moves by less than TOL_SELF when
    re-solved at rtol 1e-13 (its accuracy; TOL_TIME is 100x that)."""
    ref = reference_for(case)
    c = ref["case"]
    assert abs(ref["x"] - c.p["l"]) < 1e-11 and abs(ref["v"]) < 1e-11
    for kind, mode, t0, t1, sol in ref["pieces"]:
        t = np.linspace(t0, t1, 201)
        x, v = sol(t)
        if kind == "taut":
            M = np.array([R.taut_torque(c, *q, MARGIN, mode) for q in zip(t, x, v)])
            assert np.all(np.abs(M) <= MMAX * (1 + 1e-12))
        else:
            taut = np.array([c.taut(*q, BANG[kind] * MMAX, mode) for q in zip(t, x, v)])
            assert np.all(taut >= MARGIN - 1e-12)
    fine = reference_for(case, 1e-13)
    assert _relative(ref["T"], fine["T"]) < TOL_SELF
    for a, b in zip(ref["junctions"] + ref["mode_switches"], fine["junctions"] + fine["mode_switches"]):
        assert _relative(a, b) < TOL_SELF


def test_case1_shooting_agrees_with_the_closed_form():
    """Case 1: full torque, then free fall: x(t) = c/k^2 (cosh(k t) - 1) until the switch,
    where v^2 = 2 g (l - x) (the braking distance of a = -g reaches the rope end)."""
    l, g = 20.0, R.G
    t1 = brentq(lambda t: R.case1_v(t, M=MMAX) ** 2 - 2 * g * (l - R.case1_x(t, M=MMAX)),
                0.1, 3.0, xtol=1e-15)
    T = t1 + R.case1_v(t1, M=MMAX) / g
    ref = reference_for("ex1")
    assert _relative(ref["T"], T) < 1e-12 and _relative(ref["junctions"][0], t1) < 1e-12


# ---------------------------------------------------------------------------------------
# minimum effort: Pontryagin's conditions as a two-point boundary value problem
# ---------------------------------------------------------------------------------------
#: complex step (cases 1, 3 and 4: the hand-written accelerations are analytic in x and v)
STEP = 1e-30
BVP_TOL = 1e-8


def _accel_partials(c: R.Case, t, x, v, M):
    """(da/dx, da/dv) at fixed torque by the complex step (exact to round-off)."""
    ax = c.accel(t, x + 1j * STEP, v, M).imag / STEP
    av = c.accel(t, x, v + 1j * STEP, M).imag / STEP
    return ax, av


def _state_costate_rhs(c: R.Case, t, z, M):
    """x' = v, v' = a, lambda_x' = -dH/dx, lambda_v' = -dH/dv for H = M^2 + lambda_x v + lambda_v a."""
    x, v, lx, lv = z[:4]
    ax, av = _accel_partials(c, t, x, v, M)
    return np.vstack([v, c.accel(t, x, v, M), -lv * ax, -lx - lv * av])


def _interior_torque(c: R.Case, t, z):
    """The minimiser of H over M, -lambda_v (da/dM) / 2 (a is affine in M)."""
    return -z[3] * R.torque_gain(c, t, z[0], z[1]) / 2


def reference_effort(case: str, params: dict, T: float, Mmax: float = MMAX,
                     tol: float = BVP_TOL) -> dict:
    """min integral of M^2 dt over [0, T], from rest at x0 to rest at l, |M| <= Mmax, with the
    structure M = Mmax on [0, ts] and M = -lambda_v (da/dM)/2 inside the bounds on [ts, T].

    Both phases are mapped onto s in [0, 1] (t = ts s and t = ts + (T - ts) s) and stacked:
    y = (x, v, lambda_x, lambda_v of phase 1; the same of phase 2; cost of phase 2), ts an
    unknown parameter; conditions x = x0, v = 0 at t = 0, x = l, v = 0 at T, continuity at ts
    and the junction -lambda_v (da/dM)/2 = Mmax (the interior minimiser meets the bound).
    solve_bvp is run with the tolerance lowered in steps (1e-3, 1e-5, ``tol``), each from the
    last solution; the first guess is a smoothstep hoist, its torque from the dynamics."""
    c = R.Case(case, params)
    l, x0 = c.p["l"], c.p["x0"]

    def fun(s, y, p):
        ts = p[0]
        t2 = ts + (T - ts) * s
        M2 = _interior_torque(c, t2, y[4:8])
        return np.vstack([ts * _state_costate_rhs(c, ts * s, y[:4], Mmax + 0 * s),
                          (T - ts) * _state_costate_rhs(c, t2, y[4:8], M2), (T - ts) * M2**2])

    def bc(ya, yb, p):
        return np.array([ya[0] - x0, ya[1], yb[4] - l, yb[5], *(ya[4:8] - yb[:4]), ya[8],
                         _interior_torque(c, p[0], yb[:4]) - Mmax])

    def smoothstep(t):
        u = t / T
        x, v = x0 + (l - x0) * (3 * u**2 - 2 * u**3), (l - x0) * (6 * u - 6 * u**2) / T
        b = R.torque_gain(c, t, x, v)
        M = ((l - x0) * (6 - 12 * u) / T**2 - c.accel(t, x, v, 0.0)) / b
        return np.vstack([x, v, 0 * x, -2 * M / b])

    s, ts = np.linspace(0.0, 1.0, 60), 0.05 * T
    y = np.vstack([smoothstep(ts * s), smoothstep(ts + (T - ts) * s), 0 * s])
    p = [ts]
    for step_tol in (1e-3, 1e-5, tol):
        sol = solve_bvp(fun, bc, s, y, p=p, tol=step_tol, max_nodes=20000)
        assert sol.status == 0, sol.message
        s, y, p = sol.x, sol.y, sol.p
    ts = float(sol.p[0])
    return dict(J=Mmax**2 * ts + float(sol.y[8, -1]), ts=ts, sol=sol, case=c, T=T, Mmax=Mmax)


def replay_effort(ref: dict, rtol: float = RTOL, atol: float = ATOL) -> dict:
    """The BVP's initial costates integrated forward with DOP853 (phase 1 at Mmax to ts, then
    the interior torque): the end state and cost (an accuracy check of the BVP solution)."""
    c, T, Mmax, ts, sol = ref["case"], ref["T"], ref["Mmax"], ref["ts"], ref["sol"]
    o = dict(method="DOP853", rtol=rtol, atol=atol)

    def rhs(M_of):
        def f(t, z):
            col = np.asarray(z, float)[:, None]
            M = M_of(t, col)
            return np.append(_state_costate_rhs(c, t, col, M)[:, 0], np.square(M).ravel())
        return f
    z0 = np.append(sol.y[:4, 0], 0.0)
    z1 = solve_ivp(rhs(lambda t, z: Mmax), (0.0, ts), z0, **o).y[:, -1]
    z2 = solve_ivp(rhs(lambda t, z: _interior_torque(c, t, z)), (ts, T), z1, **o).y[:, -1]
    return dict(x=z2[0], v=z2[1], J=z2[4])


@functools.lru_cache(maxsize=None)
def package_effort(case: str, option: tuple = ()):
    return optimize(case, "effort", params=dict(option))


@functools.lru_cache(maxsize=None)
def effort_reference_for(case: str, option: tuple = ()) -> dict:
    return reference_effort(case, dict(option), package_effort(case, option).T)


#: (case, model option): case 1 is linear with the default option (the whole rope moves at v:
#: constant mass m + Mb/2), nonlinear with differentiate_inertia (a drag rho r v^2); cases 3
#: and 4 have an x- and t-dependent inertia.  Case 2 (mode switch at l - h with a jump of the
#: hanging mass: a costate jump) is not solved here.
EFFORT_CASES = [("ex1", ()), ("ex1", (("differentiate_inertia", True),)), ("ex3", ()), ("ex4", ())]


@pytest.mark.parametrize("case, option", EFFORT_CASES)
def test_effort_optimum_matches_the_boundary_value_problem(case, option):
    res = package_effort(case, option)
    assert res.status == "optimal", res.message
    assert [a[0] for a in res.arcs] == ["free"] and len(res.switching_times) == 1
    ref = effort_reference_for(case, option)
    error = (res.objective_value - ref["J"]) / ref["J"]
    # piecewise-constant torques: a restricted control class, so never below the optimum;
    # within the package's objective tolerance and its own error estimate
    assert error > -1e-10, error
    assert error < res.tolerances["tol"], error
    assert error < 1.5 * res.history[-1]["error_estimate"], (error, res.history[-1])
    # where the torque leaves its bound: the interval containing it (h ~ T/300)
    assert abs(res.switching_times[0] - ref["ts"]) < 1e-3


@pytest.mark.parametrize("case, option", EFFORT_CASES)
def test_effort_reference_is_feasible_and_accurate(case, option):
    """The BVP solution keeps the constraints it ignores inactive (|M| <= Mmax on the interior
    arc, the minimiser above Mmax on the bang arc, a taut rope, 0 <= x <= l), and the
    forward integration of its initial costates lands on x = l, v = 0 with the same cost."""
    ref = effort_reference_for(case, option)
    c, T, ts, sol = ref["case"], ref["T"], ref["ts"], ref["sol"]
    s = np.linspace(0.0, 1.0, 2001)
    y = sol.sol(s)
    t1, t2 = ts * s, ts + (T - ts) * s
    M1, M2 = _interior_torque(c, t1, y[:4]), _interior_torque(c, t2, y[4:8])
    assert np.all(M1 >= MMAX * (1 - 1e-7)) and np.all(np.abs(M2) <= MMAX * (1 + 1e-7))
    assert np.all(c.taut(t1, y[0], y[1], MMAX) > 0) and np.all(c.taut(t2, y[4], y[5], M2) > 0)
    assert np.all(y[[0, 4]] >= -1e-9) and np.all(y[[0, 4]] <= c.p["l"] + 1e-9)
    end = replay_effort(ref)
    assert abs(end["x"] - c.p["l"]) < 1e-6 and abs(end["v"]) < 1e-6
    assert abs(end["J"] - ref["J"]) / ref["J"] < 1e-9
