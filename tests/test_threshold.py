"""Threshold torque: closed forms (ex1, ex2, ex4), finite differences, simulation brackets."""
from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest
from scipy.special import exp1

from winchocp.cli import main
from winchocp.errors import InfeasibleError, IntegrationError, ParameterError
from winchocp.models import get_model
from winchocp.simulation.driver import simulate
from winchocp.thresholds.driver import search_for, threshold
from winchocp.thresholds.kernel import kernel

G = 9.81


def ex4_closed_form(l=20.0, m=20.0, Mb=10.0, r0=0.1, g=G, alpha=0.1, x0=0.0):
    """Case 4 reduces to (Mb + m) r(t) x'' = M - ms g r(t) (the Coriolis terms of eq. 3.33
    cancel), linear in x: M* makes the coefficient of the unstable mode exp(sqrt(k) t) vanish,
    M* = sqrt(k) (l - x0) (Mb + m) / int_0^inf exp(-sqrt(k) s) / r(s) ds, k = rho g/(Mb + m)."""
    sk = math.sqrt(m / l * g / (Mb + m))
    c = sk * r0 / alpha
    return sk * (l - x0) * (Mb + m) * alpha / (math.exp(c) * exp1(c))


def central_fd(fun, values: dict, name: str, rel: float = 1e-5) -> float:
    h = rel * abs(values[name])
    return (fun({**values, name: values[name] + h}) - fun({**values, name: values[name] - h})) / (2 * h)


def assert_sensitivities_match_fd(case, params, res, tol=1e-6):  # docs/threshold.md: better than 1e-6
    values, _ = get_model(case).resolve(params)
    physical = {k: values[k] for k in res.sensitivities}
    opts = {k: v for k, v in params.items() if k not in physical}

    def fun(p):
        return threshold(case, {**p, **opts}, verify=False).threshold

    for name, s in res.sensitivities.items():
        fd = central_fd(fun, physical, name)
        noise = 1e-11 * res.threshold / (1e-5 * abs(physical[name]))  # M* is good to ~1e-12
        assert abs(s - fd) <= tol * abs(s) + noise, (name, s, fd)


# -- cases 1 and 2: static threshold, closed form and analytic derivatives -------------------
@pytest.mark.parametrize("params", [{}, {"differentiate_inertia": True},
                                    {"m": 12.0, "r": 0.3, "l": 15.0, "Mb": 4.0, "g": 9.0}])
def test_ex1_is_exactly_m_g_r(params):
    values, _ = get_model("ex1").resolve(params)
    m, r, g = values["m"], values["r"], values["g"]
    res = threshold("ex1", params)
    assert res.method == "static" and res.status == "verified"
    assert res.threshold == pytest.approx(m * g * r, rel=1e-14)
    expected = {"l": 0.0, "m": g * r, "Mb": 0.0, "r": m * g, "g": m * r}
    for k, v in expected.items():
        assert res.sensitivities[k] == pytest.approx(v, rel=1e-12, abs=1e-12)
    assert res.verified == {"below": "rope_unwound", "above": "fully_wound"}


@pytest.mark.parametrize("flux", ["paper", "pickup"])
@pytest.mark.parametrize("x0", [0.0, 70.0])
def test_ex2_closed_form(flux, x0):
    l, m, r, h = 80.0, 80.0, 0.25, 20.0
    res = threshold("ex2", {"flux": flux, "x0": x0})
    hang = h if x0 < l - h else l - x0  # hanging length at the start
    assert res.threshold == pytest.approx(m / l * hang * G * r, rel=1e-13)
    dl = -m * hang * G * r / l**2 + (m / l * G * r if x0 >= l - h else 0.0)
    expected = {"l": dl, "m": hang * G * r / l, "Mb": 0.0, "r": m / l * hang * G, "g": m / l * hang * r,
                "h": m / l * G * r if x0 < l - h else 0.0}
    for k, v in expected.items():
        assert res.sensitivities[k] == pytest.approx(v, rel=1e-12, abs=1e-12), k
    assert res.status == "verified"


# -- case 4: late-time characterisation against the closed form ------------------------------
def test_ex4_paper_data():
    res = threshold("ex4")
    assert 40.25 < res.threshold <= 40.254  # the paper's bracket
    assert res.threshold == pytest.approx(ex4_closed_form(), rel=2.5e-13)  # docs: about 2e-13; measured 2.3e-13
    assert res.method == "time-domain" and res.touching["t"] is None
    assert res.integrations <= 12
    assert res.verified == {"below": "rope_unwound", "above": "fully_wound"}
    coarse = threshold("ex4", rtol=1e-10, atol=1e-12, verify=False)
    fine = threshold("ex4", rtol=1e-12, atol=1e-14, verify=False)
    assert abs(coarse.threshold / fine.threshold - 1) < 1e-10
    base = dict(l=20.0, m=20.0, Mb=10.0, r0=0.1, g=G, alpha=0.1)
    for name, s in res.sensitivities.items():
        fd = central_fd(lambda p: ex4_closed_form(**p), base, name, rel=1e-6)
        assert s == pytest.approx(fd, rel=1e-7), name


@pytest.mark.parametrize("params", [{"alpha": 1.0, "x0": 5.0}, {"Mb": 200.0, "r0": 0.2}])
def test_ex4_other_data(params):
    res = threshold("ex4", params, verify=False)
    assert res.threshold == pytest.approx(ex4_closed_form(**params), rel=1e-11)


def test_ex4_without_radius_growth_is_static_limit():
    res = threshold("ex4", {"alpha": 0.0}, verify=False)
    sk = math.sqrt(G / 30.0)
    assert res.threshold == pytest.approx(20 * G * 0.1, rel=1e-12)
    # right derivative of the closed form at alpha = 0: M_s / (sqrt(k) r0)
    assert res.sensitivities["alpha"] == pytest.approx(20 * G * 0.1 / (sk * 0.1), rel=1e-6)


def test_ex4_no_finite_time_tangency():
    """min_t v(t; M) -> 0 only as M -> M*+, at ever later times: not a regular root."""
    Ms = threshold("ex4", verify=False).threshold
    mins = []
    for rel in (1e-4, 1e-6):
        tr = simulate("ex4", {"M": Ms * (1 + rel)}, method="cvodes", t_end=60)
        peak = int(np.argmax(tr.v[: len(tr.v) // 3]))
        j = peak + int(np.argmin(tr.v[peak:]))
        mins.append((tr.t[j], tr.v[j]))
    assert mins[1][0] > mins[0][0] + 3 and 0 < mins[1][1] < mins[0][1]


# -- case 3: all inertia options, both rope thicknesses, FD sensitivities --------------------
@pytest.mark.parametrize("inertia", ["paper", "paper-components", "annulus"])
@pytest.mark.parametrize("gr", [0.02, 0.044])
def test_ex3_thresholds(inertia, gr):
    params = {"gr": gr, "inertia": inertia}
    res = threshold("ex3", params)
    assert res.method == "x-domain" and res.status == "verified"
    assert res.verified["above"] == "fully_wound" and res.verified["below"] != "fully_wound"
    assert res.threshold > 20 * G * 0.25  # above the static torque at the start, m g r0
    assert res.threshold < res.static_max  # momentum carries the rope over the peak
    assert res.integrations <= 12
    assert res.threshold == pytest.approx(ex3_reference_threshold(params), rel=1e-11)
    assert_sensitivities_match_fd("ex3", params, res)


def test_ex3_bending_off_and_static_branch():
    res = threshold("ex3", {"bending": False, "gr": 0.044})
    assert res.status == "verified"
    assert res.threshold == pytest.approx(ex3_reference_threshold({"bending": False, "gr": 0.044}), rel=1e-11)
    assert_sensitivities_match_fd("ex3", {"bending": False, "gr": 0.044}, res)
    thin = threshold("ex3", {"gr": 0.01})  # gravity torque decreasing from the start
    assert thin.method == "static" and thin.threshold == pytest.approx(20 * G * 0.25, rel=1e-13)


def ex3_reference_threshold(params: dict) -> float:
    """Case 3 from rest at x0: w = v^2 obeys w' = 2 (A(x) + M A1(x) + B(x) w), so w = w0 + M w1
    (both from 0) and the threshold is the largest M at which w touches zero:
    max(-A/A1 at x0, max over x of -w0/w1).  scipy DOP853 on the hand-written a(x, v) of
    tests/reference.py; the maximum by a fine grid, then a bounded scalar search."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import minimize_scalar

    from reference import Case

    c = Case("ex3", params)
    x0, l = c.p["x0"], c.p["l"]
    A0 = lambda x: c.accel(0.0, x, 0.0, 0.0)  # noqa: E731
    A1 = lambda x: c.accel(0.0, x, 0.0, 1.0) - A0(x)  # noqa: E731
    B = lambda x: c.accel(0.0, x, 1.0, 0.0) - A0(x)  # noqa: E731
    rhs = lambda x, y: [2 * (A0(x) + B(x) * y[0]), 2 * (A1(x) + B(x) * y[1])]  # noqa: E731
    sol = solve_ivp(rhs, (x0, l), [0.0, 0.0], method="DOP853", rtol=1e-13, atol=1e-16, dense_output=True)
    ratio = lambda x: -sol.sol(x)[0] / sol.sol(x)[1]  # noqa: E731
    xs = x0 + (l - x0) * np.geomspace(1e-7, 1.0, 4000)
    k = int(np.argmax(ratio(xs)))
    lo, hi = xs[max(k - 1, 0)], xs[min(k + 1, xs.size - 1)]
    best = minimize_scalar(lambda x: -ratio(x), bounds=(lo, hi), method="bounded",
                           options={"xatol": 1e-12 * (l - x0)})
    return max(-A0(x0) / A1(x0), float(ratio(xs[k])), -float(best.fun))


@pytest.mark.parametrize("params", [{"gr": 0.01964}, {"gr": 0.01968}, {"x0": 0.11}, {"gr": 0.0197}])
def test_ex3_touching_point_close_to_the_start(params):
    """Just above the critical gr = 2 pi r0^2 / l (0.0196350 at the paper's data) the gravity
    torque peaks a few cm after the start: the dip of w below zero at the static torque is
    shorter than the survey grid (0.05 m).  It was missed, and the static value (49.05)
    returned with dM*/dgr = 0 (found by an audit: 6.6e-7 low at gr = 0.01968)."""
    res = threshold("ex3", params)
    ref = ex3_reference_threshold(params)
    assert res.method == "x-domain" and res.status == "verified"
    assert res.threshold > 20 * G * 0.25 * (1 + 1e-9) or "x0" in params
    assert res.threshold == pytest.approx(ref, rel=1e-11)
    assert_sensitivities_match_fd("ex3", params, res)


@pytest.mark.parametrize("params", [{"r0": 1e-4}, {"gr": 1e3}, {"l": 1e6}, {"l": 1e30}])
def test_ex3_extreme_geometry_fails_at_once_and_says_where(params, monkeypatch):
    """A drum radius of 0.1 mm, a rope 1e3 m^2/m thick or 1e6 m long: the first survey
    interval would take thousands of steps.  A larger step budget solved the first two but
    let the third run for minutes; the budget stays, and the failure says where after a
    handful of integrator calls (the search's own count; each call is bounded by CVODES's
    max_num_steps), whatever the machine's speed."""
    from winchocp.thresholds.search import Search

    searches, init = [], Search.__init__

    def recorded(self, *args, **kwargs):
        init(self, *args, **kwargs)
        searches.append(self)

    monkeypatch.setattr(Search, "__init__", recorded)
    with pytest.raises(IntegrationError, match=r"integrator failed at M = .*CV_TOO_MUCH_WORK"):
        threshold("ex3", params)
    assert searches and 1 <= sum(s.calls for s in searches) <= 10


@pytest.mark.parametrize("params", [{"alpha": 50.0}, {"r0": 1e-4}, {"g": 1e-6}])
def test_ex4_default_search_range_follows_the_growing_radius(params):
    """The default range was 100 x the gravity torque at t = 0: [19.6, 1962] N m for
    alpha = 50, whose threshold is 2765 N m ('no threshold in reach'; an audit)."""
    res = threshold("ex4", params)
    assert res.status == "verified"
    assert res.threshold == pytest.approx(ex4_closed_form(**params), rel=1e-9)


def test_ex4_slow_gravity_is_verified_on_its_own_time_scale():
    """g = 1e-6: the threshold runs take ~1e5 s; the verification used 5 spans x 100 = 1e4 s
    and both runs ended at t_end (verification_failed; an audit)."""
    res = threshold("ex4", {"g": 1e-6}, max_torque=0.01)
    assert res.threshold == pytest.approx(ex4_closed_form(g=1e-6), rel=1e-9)
    assert res.status == "verified", res.message
    assert res.verified == {"below": "rope_unwound", "above": "fully_wound"}


@pytest.mark.parametrize("case, params", [("ex2", {"h": 79.9}), ("ex2", {"h": 79.99}), ("ex2", {"x0": 30.0}),
                                          ("ex1", {"l": 1e-300})])
def test_static_thresholds_stay_static(case, params):
    """A flat gravity torque (case 2 with the rope end on the ground) has round-off of
    ~1e-14 in its slope: no dip near x0 (a review caught the x-domain answer with a touching
    point 3.5e-5 m after the start, and 4 extra integrations per call).  A rope of 1e-300 m
    still has the static threshold m g r (its derivatives overflow, not the torque)."""
    res = threshold(case, params, verify=False)
    values, _ = get_model(case).resolve(params)
    hang = min(values.get("h", values["l"]), values["l"] - values["x0"])
    assert res.method == "static" and res.integrations <= 2
    assert res.threshold == pytest.approx(values["m"] / values["l"] * hang * G * values["r"], rel=1e-13)


def test_ex3_paper_claim_equilibrium_torque():
    """gr = 0.02: 49.05 N m (= m g r0) is not enough; the threshold is 49.0520776 N m."""
    res = threshold("ex3", verify=False)
    assert res.threshold == pytest.approx(ex3_reference_threshold({}), rel=1e-11)  # 49.0520775752
    tr = simulate("ex3", {"M": 49.051}, method="cvodes", t_end=200)
    assert tr.status != "fully_wound" and tr.x.max() < 1.0


def test_ex3_tolerance_levels_and_warm_start():
    a = threshold("ex3", {"gr": 0.044}, rtol=1e-10, atol=1e-12, verify=False)
    b = threshold("ex3", {"gr": 0.044}, rtol=1e-12, atol=1e-14, verify=False)
    assert abs(a.threshold / b.threshold - 1) < 1e-10
    near = threshold("ex3", {"gr": 0.045}, verify=False)
    warm = threshold("ex3", {"gr": 0.045}, verify=False, start=a)
    assert warm.threshold == pytest.approx(near.threshold, rel=1e-12)
    assert warm.integrations < near.integrations


# -- the derivatives the solver relies on ---------------------------------------------------
@pytest.mark.parametrize("case", ["ex3", "ex4"])
def test_variational_sensitivities_match_fd_and_casadi(case):
    K = kernel(case, {})
    values, _ = K.model.resolve({})
    job = search_for(K, values, math.inf, 1e-12)
    M, y0, lo, hi = (52.0, [0.4], 0.0, 6.0) if case == "ex3" else (40.0, [0.0, 0.0], 0.0, 15.0)
    Y, S = job.integrate("full", "end", y0, M, 0, lo, hi)
    dy, dp = K.dirs["full"]
    P0 = np.concatenate([job.p(M), [lo, hi]])

    def final(y, P):
        F = ca.integrator("plain", "cvodes", K.spec, 0.0, 1.0, {"abstol": 1e-13, "reltol": 1e-12})
        return np.array(F(x0=y, p=P)["xf"]).ravel()

    for c, j in enumerate(dp):  # parameter directions, against central differences
        h = 1e-4 * (abs(P0[j]) or 1.0)
        Pp, Pm = P0.copy(), P0.copy()
        Pp[j] += h
        Pm[j] -= h
        fd = (final(y0, Pp) - final(y0, Pm)) / (2 * h)
        np.testing.assert_allclose(S[len(dy) + c, :, -1], fd, rtol=1e-6, atol=1e-8 * np.abs(fd).max())
    # CasADi's own integrator derivative of the same system agrees with the variational one
    ya, Pm_ = ca.MX.sym("y", K.ny), ca.MX.sym("P", K.nP)
    F = ca.integrator("plain", "cvodes", K.spec, 0.0, 1.0, {"abstol": 1e-13, "reltol": 1e-12})
    jac = ca.Function("j", [ya, Pm_], [ca.jacobian(F(x0=ya, p=Pm_)["xf"], Pm_)])
    J = np.array(jac(y0, P0))
    np.testing.assert_allclose(J[:, dp].T, S[len(dy):, :, -1], rtol=1e-7, atol=1e-9 * np.abs(J).max())


# -- errors ----------------------------------------------------------------------------------
def test_bad_input_and_infeasible():
    with pytest.raises(ParameterError):
        threshold("ex3", {"M": 50})
    with pytest.raises(ParameterError):
        threshold("ex3", {"v0": 1.0})
    with pytest.raises(ParameterError):
        threshold("ex3", {"grr": 0.02})
    with pytest.raises(InfeasibleError, match="search range"):
        threshold("ex3", {"gr": 0.044}, max_torque=50.0)
    with pytest.raises(InfeasibleError):
        threshold("ex1", max_torque=40.0)


@pytest.mark.parametrize("kwargs, name", [
    ({"max_torque": math.nan}, "max_torque"), ({"max_torque": -5.0}, "max_torque"),
    ({"max_torque": True}, "max_torque"), ({"grid": 1}, "grid"), ({"grid": 10}, "grid"),
    ({"params": {"inertia": "paper"}, "options": {"inertia": "annulus"}}, "inertia"),
    ({"params": {"x0": 20.0}}, "x0"), ({"params": ["gr", 0.02]}, "params"),
])
def test_bad_arguments_name_themselves(kwargs, name):
    with pytest.raises(ParameterError) as info:
        threshold("ex3", **kwargs)
    assert info.value.name == name and info.value.allowed


def test_unknown_name_does_not_offer_M():
    """M is the unknown of the computation: the list of allowed names leaves it out."""
    with pytest.raises(ParameterError) as info:
        threshold("ex1", {"rr": 1.0})
    assert "did you mean 'r'" in str(info.value)
    assert "M" not in info.value.allowed.split(", ")


# -- CLI -------------------------------------------------------------------------------------
def test_cli_threshold_json(capsys):
    assert main(["threshold", "ex4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("case", "params", "options", "threshold", "sensitivities", "method", "iterations",
                "integrations", "touching", "verified"):
        assert key in out
    assert set(out["sensitivities"]) == {"l", "m", "Mb", "r0", "alpha", "g"}
    assert set(out["touching"]) == {"t", "x"} and set(out["verified"]) == {"below", "above"}
    assert 40.25 < out["threshold"] <= 40.254


@pytest.mark.parametrize("argv", [["threshold", "ex3", "--set", "M=50"],
                                  ["threshold", "ex9"],
                                  ["threshold", "ex3", "--set", "gr=-1"],
                                  ["sweep", "ex3", "--param", "bending", "--from", "0", "--to", "1", "--num", "2"],
                                  ["sweep", "ex3", "--param", "gr", "--from", "0.01", "--to", "0.02", "--num", "0"],
                                  # checked before the first solve (x0 = l at the last value)
                                  ["sweep", "ex3", "--param", "x0", "--from", "0", "--to", "20", "--num", "3"],
                                  ["sweep", "ex3", "--param", "gr", "--from", "0.01", "--to", "0.02", "--num", "3",
                                   "--set", "gr=0.5"],
                                  ["sweep", "ex3", "--param", "gr", "--from", "0.01", "--to", "0.02",
                                   "--num", "1000000000"],
                                  ["threshold", "ex1", "--max-torque", "nan"],
                                  ["sweep", "ex1", "--param", "M", "--from", "1", "--to", "2", "--num", "2"]])
def test_cli_bad_input_exit_2(argv, capsys):
    assert main(argv) == 2
    out, err = capsys.readouterr()
    err = err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "M* =" not in err  # nothing was solved before the input was rejected


def test_sweep_downwards_into_the_static_range_stays_cheap():
    """Continuation from an x-domain neighbour into a static point (ex3, gr 0.05 -> 0.015):
    Newton is given a few steps before the survey takes over (it took 30 integrations)."""
    from winchocp import sweep

    rows = sweep("ex3", "gr", np.linspace(0.05, 0.015, 4))
    assert rows[-1]["method"] == "static" and rows[-1]["threshold"] == pytest.approx(20 * 9.81 * 0.25, rel=1e-12)
    assert max(r["integrations"] for r in rows) <= 12


def test_cli_sweep_counts_the_points_without_a_threshold(tmp_path, capsys):
    """gr 0.043 and 0.05 have thresholds above 52 N m: their rows are NaN with the reason,
    and the summary says how many (it said '6 thresholds written')."""
    argv = ["sweep", "ex3", "--param", "gr", "--from", "0.015", "--to", "0.05", "--num", "6",
            "--max-torque", "52", "--out", str(tmp_path)]
    assert main(argv) == 0
    assert "(2 without a threshold in reach" in capsys.readouterr().out


def test_cli_max_torque(capsys):
    """--max-torque sets the upper end of the search: below m g r = 49.05 N m (case 1) there
    is no threshold; above it the answer does not depend on it."""
    assert main(["threshold", "ex1", "--max-torque", "40"]) == 2
    assert "max_torque = 40" in capsys.readouterr().err
    assert main(["threshold", "ex1", "--max-torque", "60", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["threshold"] == pytest.approx(20 * 9.81 * 0.25, rel=1e-12)


def test_cli_sweep(tmp_path, capsys):
    argv = ["sweep", "ex3", "--param", "gr", "--from", "0.015", "--to", "0.05", "--num", "6",
            "--out", str(tmp_path)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "6/6" in err
    lines = (tmp_path / "threshold_sweep_ex3_gr.csv").read_text().splitlines()
    head = lines[0].split(",")
    assert len(lines) == 7 and head[:3] == ["gr", "threshold", "static_max"]
    rows = [dict(zip(head, ln.split(","))) for ln in lines[1:]]
    assert rows[0]["method"] == "static" and rows[-1]["method"] == "x-domain"
    assert all(float(r["threshold"]) <= float(r["static_max"]) + 1e-9 for r in rows)
    assert (tmp_path / "threshold_sweep_ex3_gr.png").stat().st_size > 1000


def test_result_serialisation():
    res = threshold("ex3", {"gr": 0.044}, verify=False)
    d = json.loads(res.to_json())
    assert d["threshold"] == res.threshold and isinstance(d["history"], list)
    assert res.status == "unverified" and "sensitivities" in res.summary()


# -- random parameter sets -------------------------------------------------------------------
from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=12, deadline=None, derandomize=True)
@given(l=st.floats(5, 40), m=st.floats(2, 40), Mb=st.floats(1, 50), r0=st.floats(0.05, 0.5),
       alpha=st.floats(0.02, 0.5))
def test_ex4_closed_form_random(l, m, Mb, r0, alpha):
    p = dict(l=l, m=m, Mb=Mb, r0=r0, alpha=alpha)
    res = threshold("ex4", p, verify=False)
    assert res.threshold == pytest.approx(ex4_closed_form(**p), rel=1e-10)
    assert res.integrations <= 12


@settings(max_examples=6, deadline=None, derandomize=True)
@given(gr=st.floats(0.005, 0.08), m=st.floats(5, 40), r0=st.floats(0.1, 0.4),
       inertia=st.sampled_from(["paper", "paper-components", "annulus"]), bending=st.booleans())
def test_ex3_random_is_bracketed_by_simulation(gr, m, r0, inertia, bending):
    res = threshold("ex3", dict(gr=gr, m=m, r0=r0, inertia=inertia, bending=bending))
    assert res.status == "verified", res.message
    assert res.threshold >= res.static_torque * (1 - 1e-12)


def test_sweep_is_part_of_the_python_api():
    """The continuation lived in the CLI module; it is winchocp.sweep now (an audit)."""
    import winchocp

    rows = winchocp.sweep("ex3", "gr", [0.03, 0.035], {"bending": False})
    for row in rows:
        alone = threshold("ex3", {"gr": row["gr"], "bending": False}, verify=False)
        assert row["threshold"] == pytest.approx(alone.threshold, rel=1e-11)
        assert row["dM/dgr"] == pytest.approx(alone.sensitivities["gr"], rel=1e-6)
    for args, name in ((("ex3", "bending", [0, 1]), "param"), (("ex3", "M", [1, 2]), "param"),
                       (("ex3", "gr", [0.02], {"gr": 0.03}), "params"), (("ex3", "grr", [0.02]), "grr")):
        with pytest.raises(ParameterError) as info:
            winchocp.sweep(*args)
        assert info.value.name == name


def test_coarse_sweep_restarts_cold_when_the_continuation_guess_is_far_off():
    """ex4, alpha 0 -> 25 -> 50: the guess from the neighbour ran the integration out of its
    domain (CV_TOO_MUCH_WORK at M = 8597), and the whole sweep stopped (a review)."""
    import winchocp

    rows = winchocp.sweep("ex4", "alpha", [0.0, 25.0, 50.0])
    assert [r["error"] for r in rows] == ["", "", ""]
    for r in rows[1:]:
        assert r["threshold"] == pytest.approx(ex4_closed_form(alpha=r["alpha"]), rel=1e-9)


def test_sweep_reads_its_values_once_and_checks_its_arguments_first():
    import winchocp

    rows = winchocp.sweep("ex3", "gr", (g for g in [0.03, 0.035]))
    assert [r["gr"] for r in rows] == [0.03, 0.035]
    for kwargs, name in (({"values": 0.02}, "values"), ({"values": [0.02], "progress": 5}, "progress")):
        with pytest.raises(ParameterError) as info:
            winchocp.sweep("ex3", "gr", **kwargs)
        assert info.value.name == name


@pytest.mark.parametrize("argv, flag", [(["--param", "bending"], "--param"),
                                        (["--param", "gr", "--set", "gr=0.03"], "--set")])
def test_cli_sweep_errors_name_the_flag(argv, flag, capsys):
    rc = main(["sweep", "ex3", *argv, "--from", "0.01", "--to", "0.02", "--num", "2"])
    assert rc == 2 and capsys.readouterr().err.startswith(f"winchocp: error: {flag}:")


def test_overflowing_case_4_is_refused_without_a_traceback(capsys):
    """alpha = 1e200: numpy's eigvals raised LinAlgError through the CLI (a review)."""
    assert main(["threshold", "ex4", "--set", "alpha=1e200"]) == 2
    err = capsys.readouterr().err
    assert "overflow" in err and "Traceback" not in err


def test_scalar_searches_end_where_doubles_cannot_resolve_the_tolerance():
    """At x ~ 1e28 the spacing of doubles is ~2e12: a fixed xtol of 1e-10 m was never reached
    and the golden-section search of static_max looped forever (case 3 with l = 1e30)."""
    from winchocp.thresholds.search import bisect, golden_max

    assert golden_max(lambda x: -(x - 3e28) ** 2 / 1e56, 1e28, 5e28, 1e-10) == pytest.approx(0.0, abs=1e-12)
    assert bisect(lambda x: x - 3e28, 1e28, 5e28, 1e-14) == pytest.approx(3e28, rel=1e-14)

