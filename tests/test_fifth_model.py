"""A fifth drum, defined here in one class, works with every solver and the command line.

``PayloadDrum`` is case 1 (circumferential winding, constant radius) with a payload
``m_load`` at the rope end: it hangs with the free rope, so ``ms = m (1 - x/l) + m_load``,
and the tension at the drum carries it, ``S = ms (a + g)``.  With the drum equation of case 1,
``(Mb/2 + mb) r a = M - r S``, the motion is

    (m + Mb/2 + m_load) a = M/r - g (m (1 - x/l) + m_load),

linear in x: ``a = c + k^2 x`` with ``k^2 = m g / (l J)``, ``c = (M/r - (m + m_load) g)/J``,
``J = m + Mb/2 + m_load``, so from rest at x = 0 ``x(t) = (c/k^2)(cosh(k t) - 1)`` and the
rope is wound at ``T = arccosh(1 + l k^2/c)/k``.  The threshold torque is the static torque
at the start, ``M* = (m + m_load) g r`` (the gravity torque only falls as the rope winds).
The time-optimal hoist with |M| <= Mmax and S >= 0 is full torque, then the free-fall arc
S = 0 (a = -g) that stops at x = l: ``l - x(t1) = v(t1)^2/(2 g)``, ``T = t1 + v(t1)/g``.

The references below are these closed forms and a scipy DOP853 solution of the ODE above;
nothing of the package's own output is taken as a reference.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq, root

import winchocp
from winchocp import MODELS, ParameterError, get_model, optimize, simulate, threshold
from winchocp.cli import main
from winchocp.models import Model, Parameter, Physics, common_parameters, hanging_rope

G = 9.81
MMAX = 80.0  #: the default torque bound of optimize (N m)


class PayloadDrum(Model):
    """Case 1 with a payload ``m_load`` (kg) at the rope end (module docstring)."""

    name = "payload"
    aliases = ("hook", "payload-drum")
    title = "circumferential winding with a payload at the rope end"
    equations = "(3.1)-(3.6) with a payload"
    parameters = tuple(common_parameters(M=75.0, l=20, m=20, Mb=10, r=0.25, g=G, x0=0, v0=0).values()) + (
        Parameter("m_load", "kg", 5.0, "payload hanging at the rope end", low=0.0, low_open=False),
    )
    t_end = 20.0
    ocp_T = 8.0  #: s (the minimum hoisting time at Mmax = 80 N m is 4.09 s)
    holding_torque_hint = "(m + m_load) g r"

    def physics(self, s, options):
        p = s.p
        rho, ms_rope, mb = hanging_rope(s)
        ms = ms_rope + p["m_load"]
        r = p["r"]
        omega = s.v / r
        drum = (p["Mb"] / 2 + mb) * r**2 * (s.a / r) - (p["M"] - r * s.S)
        kinetic = 0.5 * (p["Mb"] / 2) * r**2 * omega**2 + 0.5 * (p["m"] + p["m_load"]) * s.v**2
        potential = -0.5 * rho * p["g"] * (p["l"] - s.x) ** 2 - p["m_load"] * p["g"] * (p["l"] - s.x)
        return Physics(ms=ms, mb=mb, r=r, omega=omega, drum=drum, kinetic=kinetic, potential=potential)


DEFAULTS = dict(M=75.0, l=20.0, m=20.0, Mb=10.0, r=0.25, g=G, m_load=5.0)


@pytest.fixture(scope="module", autouse=True)
def payload():
    model = winchocp.register_model(PayloadDrum)
    yield model
    winchocp.unregister_model(PayloadDrum.name)


# -- the references -------------------------------------------------------------------------
def constants(M, l, m, Mb, r, g, m_load):
    J = m + Mb / 2 + m_load
    return (M / r - (m + m_load) * g) / J, m * g / (l * J)


def wound_time(**p):
    c, k2 = constants(**p)
    return math.acosh(1 + p["l"] * k2 / c) / math.sqrt(k2)


def scipy_run(M, l, m, Mb, r, g, m_load, x0=0.0):
    """DOP853 on x' = v, v' = a(x) (module docstring) from rest at x0, stopped at x = l or 0."""
    J = m + Mb / 2 + m_load

    def rhs(t, y):
        return [y[1], (M / r - g * (m * (1 - y[0] / l) + m_load)) / J]

    def wound(t, y):
        return y[0] - l

    def unwound(t, y):
        return y[0]
    wound.terminal, wound.direction = True, 1
    unwound.terminal, unwound.direction = True, -1
    return solve_ivp(rhs, (0.0, 100.0), [x0, 0.0], method="DOP853", rtol=1e-12, atol=1e-14,
                     dense_output=True, events=(wound, unwound))


def minimum_time(Mmax, l, m, Mb, r, g, m_load, **_):
    c, k2 = constants(Mmax, l, m, Mb, r, g, m_load)
    k = math.sqrt(k2)
    x = lambda t: c / k2 * (math.cosh(k * t) - 1)
    v = lambda t: c / k * math.sinh(k * t)
    t1 = brentq(lambda t: l - x(t) - v(t) ** 2 / (2 * g), 1e-9, 100.0, xtol=1e-15)
    return t1 + v(t1) / g, t1


def minimum_effort(T, Mmax, l, m, Mb, r, g, m_load, **_):
    """min of the integral of M^2 over [0, T] from rest at 0 to rest at l, |M| <= Mmax.

    Pontryagin: M = sat(-lambda_v / (2 r J)) with lambda_v'' = k^2 lambda_v (the bound acts
    on the control only, not on the costates), so M = min(Mmax, A cosh(k t) + B sinh(k t))
    (the lower bound and S >= 0 stay inactive here); x(T) = l and v(T) = 0 fix A and B.
    Returns the effort, the torque (a function of t) and the time where it leaves Mmax.
    """
    J = m + Mb / 2 + m_load
    k = math.sqrt(m * g / (l * J))

    def torque(A, B):
        free = lambda t: A * math.cosh(k * t) + B * math.sinh(k * t)
        t_sat = brentq(lambda t: free(t) - Mmax, 0.0, T, xtol=1e-15) if free(0.0) > Mmax else 0.0
        return (lambda t: Mmax if t < t_sat else free(t)), t_sat

    def end_state(A, B):
        M, t_sat = torque(A, B)
        rhs = lambda t, y: [y[1], (M(t) / r - g * (m * (1 - y[0] / l) + m_load)) / J]
        y = np.zeros(2)
        for t0, t1 in ((0.0, t_sat), (t_sat, T)):   # the kink of M at t_sat: two pieces
            if t1 > t0:
                y = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=1e-13, atol=1e-14).y[:, -1]
        return y - [l, 0.0]

    sol = root(lambda ab: end_state(*ab), [Mmax * 1.5, -Mmax * 1.5], tol=1e-13)
    assert sol.success, sol.message
    M, t_sat = torque(*sol.x)
    effort = Mmax**2 * t_sat + quad(lambda t: M(t) ** 2, t_sat, T, epsabs=0.0, epsrel=1e-13)[0]
    return effort, M, t_sat


# -- simulate -------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["idas", "cvodes"])
@pytest.mark.parametrize("params", [{}, {"m_load": 12.5, "M": 90.0}, {"m_load": 0.0}])
def test_simulate_against_the_closed_form(method, params):
    p = {**DEFAULTS, **params}
    tr = simulate("payload", params, method=method)
    assert tr.case == "payload" and tr.status == "fully_wound" and tr.success
    T = wound_time(**p)
    # the package runs at rtol 1e-10: its errors are a few 1e-10 relative in T, ~1e-8 m in x
    assert abs(tr.t_final - T) < 2e-9 * T, (tr.t_final, T)
    c, k2 = constants(**p)
    k = math.sqrt(k2)
    np.testing.assert_allclose(tr.x, c / k2 * (np.cosh(k * tr.t) - 1), rtol=0, atol=1e-7)
    np.testing.assert_allclose(tr.v, c / k * np.sinh(k * tr.t), rtol=0, atol=5e-8)
    ms = p["m"] * (1 - tr.x / p["l"]) + p["m_load"]
    np.testing.assert_allclose(tr.ms, ms, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tr.S, ms * (c + k2 * tr.x + G), rtol=1e-12, atol=1e-12)  # at the state
    assert tr.energy_balance_error < 3e-10 * tr.extra["work"][-1]   # J (the work is ~6000 J)


@pytest.mark.parametrize("method", ["idas", "cvodes"])
@pytest.mark.parametrize("params, status", [({"M": 70.0}, "fully_wound"),
                                            # 45 N m < ms(x0) g r = 49.05 N m: the load pays out
                                            ({"M": 45.0, "x0": 5.0}, "rope_unwound")])
def test_simulate_against_scipy(method, params, status):
    """The trajectory follows the DOP853 solution of the equation of motion written here."""
    tr = simulate("payload", params, method=method)
    ref = scipy_run(**{**DEFAULTS, **params})
    which = 0 if status == "fully_wound" else 1
    assert tr.status == status and ref.t_events[which].size == 1
    assert abs(tr.t_final - ref.t_events[which][0]) < 2e-9 * tr.t_final
    y = ref.sol(tr.t)
    assert np.max(np.abs(tr.x - y[0])) < 5e-8 and np.max(np.abs(tr.v - y[1])) < 5e-8


# -- threshold ------------------------------------------------------------------------------
@pytest.mark.parametrize("params", [{}, {"m_load": 12.5, "r": 0.3}, {"m_load": 0.0, "m": 30.0}])
def test_threshold_is_the_static_torque(params):
    p = {**DEFAULTS, **params}
    res = threshold("payload", params)
    load = p["m"] + p["m_load"]
    assert res.method == "static" and res.status == "verified" and res.success
    assert res.threshold == pytest.approx(load * p["g"] * p["r"], rel=1e-12)
    expected = {"l": 0.0, "m": p["g"] * p["r"], "Mb": 0.0, "r": load * p["g"],
                "g": load * p["r"], "m_load": p["g"] * p["r"]}
    assert set(res.sensitivities) == set(expected)
    for name, value in expected.items():
        assert res.sensitivities[name] == pytest.approx(value, rel=1e-12, abs=1e-12), name
    assert res.verified == {"below": "rope_unwound", "above": "fully_wound"}


def test_threshold_sensitivities_by_finite_differences():
    sens = threshold("payload", verify=False).sensitivities
    for name, h in (("m_load", 1e-3), ("r", 1e-5)):
        up = threshold("payload", {name: DEFAULTS[name] + h}, verify=False).threshold
        down = threshold("payload", {name: DEFAULTS[name] - h}, verify=False).threshold
        assert (up - down) / (2 * h) == pytest.approx(sens[name], rel=1e-8), name


# -- optimize -------------------------------------------------------------------------------
def test_optimize_time_against_the_closed_form():
    res = optimize("payload", objective="time")
    assert res.status == "optimal" and res.success, res.message
    T, t1 = minimum_time(Mmax=MMAX, **DEFAULTS)
    assert res.T == pytest.approx(T, rel=5e-9)
    assert len(res.switching_times) == 1 and res.switching_times[0] == pytest.approx(t1, rel=5e-9)
    assert abs(res.x[-1] - DEFAULTS["l"]) < 1e-8 and abs(res.v[-1]) < 1e-8


def test_optimize_effort_against_pontryagin():
    """Fixed T = ocp_T = 8 s: the continuous optimum is
    :func:`minimum_effort` (full torque, then the unconstrained arc); the piecewise-constant
    torque on 200 intervals (h = 0.04 s) can only do worse, by at most ~(h k)^2 / 12 = 4e-5
    relative.  Replayed through the DOP853 ODE written here, the optimal torque ends at x = l
    at rest."""
    res = optimize("payload", objective="effort")
    assert res.status == "optimal" and res.success, res.message
    assert res.T == pytest.approx(PayloadDrum.ocp_T)
    best, M_opt, t_sat = minimum_effort(T=res.T, Mmax=MMAX, **DEFAULTS)
    assert best * (1 - 1e-9) <= res.objective_value <= best * (1 + 5e-5), (res.objective_value, best)
    h = res.T / res.mesh.intervals
    assert res.switching_times[0] == pytest.approx(t_sat, abs=h)        # within an interval
    # a piecewise-constant torque is off by at most its change over one interval
    tt = np.linspace(t_sat, res.T, 2001)
    slope = np.max(np.abs(np.diff(np.vectorize(M_opt)(tt)) / np.diff(tt)))
    assert np.max(np.abs(res.M - np.vectorize(M_opt)(res.t))) <= slope * h
    breaks, values = res.torque_schedule()
    p = DEFAULTS
    J = p["m"] + p["Mb"] / 2 + p["m_load"]
    y = np.array([0.0, 0.0])
    for t0, t1, M in zip(breaks[:-1], breaks[1:], values):
        def rhs(t, q, M=M):
            return [q[1], (M / p["r"] - G * (p["m"] * (1 - q[0] / p["l"]) + p["m_load"])) / J]
        y = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    assert abs(y[0] - p["l"]) < 1e-6 and abs(y[1]) < 1e-6, y


def test_optimize_peak_against_the_closed_form():
    """Fixed T = 8 s: the least peak P is the torque bound whose minimum time (full torque,
    then the free-fall arc) is T."""
    res = optimize("payload", objective="peak")
    assert res.status == "optimal" and res.success, res.message
    M_star = (DEFAULTS["m"] + DEFAULTS["m_load"]) * G * DEFAULTS["r"]
    P = brentq(lambda P: minimum_time(Mmax=P, **DEFAULTS)[0] - res.T, M_star * (1 + 1e-9), MMAX, xtol=1e-13)
    assert res.objective_value == pytest.approx(P, rel=1e-7)
    assert np.max(np.abs(res.M)) <= P * (1 + 1e-7) and np.min(res.S) > -1e-6
    assert [a[0] for a in res.arcs] == ["upper", "taut"]


def test_optimize_refuses_a_bound_below_the_holding_torque():
    M_star = (DEFAULTS["m"] + DEFAULTS["m_load"]) * G * DEFAULTS["r"]
    with pytest.raises(winchocp.InfeasibleError) as info:
        optimize("payload", params={"Mmax": 0.99 * M_star})
    assert f"{M_star:g} N m" in str(info.value) and PayloadDrum.holding_torque_hint in str(info.value)


# -- the command line -----------------------------------------------------------------------
def test_cases_lists_the_new_drum(capsys):
    assert main(["cases"]) == 0
    out = capsys.readouterr().out
    assert "payload (aliases: hook, payload-drum): circumferential winding with a payload" in out
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("m_load"))
    assert "kg" in line and "payload hanging at the rope end" in line and ">= 0" in line
    assert main(["cases", "--json"]) == 0
    listing = {c["case"]: c for c in json.loads(capsys.readouterr().out)}
    assert set(listing) >= {"ex1", "ex2", "ex3", "ex4", "payload"}
    params = {q["name"]: q for q in listing["payload"]["parameters"]}
    assert params["m_load"]["unit"] == "kg" and params["m_load"]["default"] == 5.0
    assert set(params) == {"M", "l", "m", "Mb", "r", "g", "x0", "v0", "m_load"}


def test_simulate_command_runs_the_new_drum(capsys):
    assert main(["simulate", "hook", "--json", "--set", "m_load=12.5", "--set", "M=90"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["case"] == "payload" and rep["status"] == "fully_wound"
    assert rep["t_final"] == pytest.approx(wound_time(**{**DEFAULTS, "m_load": 12.5, "M": 90.0}), rel=1e-8)


def test_every_parameter_is_declared_with_unit_default_range_and_description():
    for model in MODELS.values():
        for p in model.parameters:
            where = f"{model.name}.{p.name}"
            assert p.unit.strip() and p.description.strip(), where
            assert p.low < p.high and p.unit in p.allowed, where
            assert p.check(p.default) == p.default, where         # the default is in range
            assert p.role in ("physical", "initial"), where
        for o in model.options:
            assert o.description.strip() and o.default in o.choices, f"{model.name}.{o.name}"
        assert {"M", "l", "g"} <= set(model.physical) and {"x0", "v0"} <= set(model.parameter_map)


# -- the registry -----------------------------------------------------------------------------
def test_register_model_refuses_taken_names_and_non_models(payload):
    with pytest.raises(ParameterError, match="registered already"):
        winchocp.register_model(PayloadDrum)

    class TakesAnAlias(PayloadDrum):
        name = "payload5"
        aliases = ("circumferential",)          # the alias of ex1

    class TakesAName(PayloadDrum):
        name = "ex1"
        aliases = ()

    class Nameless(PayloadDrum):
        name = ""
        aliases = ()

    for cls in (TakesAnAlias, TakesAName):
        with pytest.raises(ParameterError, match="taken|registered already"):
            winchocp.register_model(cls)
    with pytest.raises(ParameterError, match="no name"):
        winchocp.register_model(Nameless)
    for bad in (object, object(), "ex1", 42, Model.physics):
        with pytest.raises(ParameterError, match="not a Model"):
            winchocp.register_model(bad)
    assert get_model("ex1").title == "circumferential winding, constant radius"   # unchanged
    assert "payload5" not in MODELS


def test_models_is_read_only(payload):
    with pytest.raises(TypeError):
        MODELS["x"] = payload
    with pytest.raises(TypeError):
        del MODELS["payload"]
    assert MODELS["payload"] is payload


def test_get_model_by_name_and_alias(payload):
    for key in ("payload", "hook", "HOOK", " Payload-Drum ", payload):
        assert get_model(key) is payload
    with pytest.raises(ParameterError, match="did you mean 'hook'"):
        get_model("hoook")


def test_unregister_model():
    class Temporary(PayloadDrum):
        name = "payload2"
        aliases = ("hook2",)

    model = winchocp.register_model(Temporary)
    assert MODELS["payload2"] is model and get_model("hook2") is model
    winchocp.unregister_model("hook2")             # by alias: the model and all its names go
    assert "payload2" not in MODELS
    for key in ("payload2", "hook2"):
        with pytest.raises(ParameterError):
            get_model(key)
    with pytest.raises(ParameterError):
        winchocp.unregister_model("payload2")
    again = winchocp.register_model(Temporary())     # the names are free again
    winchocp.unregister_model(again.name)
