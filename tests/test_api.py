"""The Python API itself: import cost, declarations, names, bad input, results, the DAEs.

Checks the contract of issue 2 (parameters with unit/description/range and the paper's data,
aliases, ParameterError naming the argument with a suggestion, the bad-input table, frozen
results that round-trip through JSON, S the only algebraic variable, every physical
parameter a symbol of p, and the ODE form = the DAE with S eliminated).
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import subprocess
import sys
import zlib
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import winchocp
from winchocp import (EventRecord, IntegrationError, MODELS, ParameterError, Trajectory, get_model,
                      simulate, simulate_many)

ROOT = Path(__file__).resolve().parent.parent

#: the paper's data sets (docs/model.md); g = 9.81 and x0 = v0 = 0 for every case
PAPER = {
    "ex1": dict(l=20, M=49.25, Mb=10, r=0.25, m=20),
    "ex2": dict(l=80, M=60, Mb=10, r=0.25, m=80, h=20, x0=0),
    "ex3": dict(l=20, M=50, Mb=10, r0=0.25, m=20, gr=0.02),
    "ex4": dict(l=20, Mb=10, r0=0.1, alpha=0.1, m=20, M=40.254),
}
#: parameter names exactly as docs/model.md names them
NAMES = {
    "ex1": {"M", "l", "m", "Mb", "r", "g", "x0", "v0", "phi_w"},
    "ex2": {"M", "l", "m", "Mb", "r", "g", "x0", "v0", "h"},
    "ex3": {"M", "l", "m", "Mb", "r0", "g", "x0", "v0", "gr"},
    "ex4": {"M", "l", "m", "Mb", "r0", "g", "x0", "v0", "alpha"},
}
#: options and their defaults (docs/model.md: the paper's where it is self-consistent, else
#: the validated value)
OPTIONS = {
    "ex1": {"differentiate_inertia": ((False, True), False), "wound_gravity": ((False, True), False)},
    "ex2": {"flux": (("paper", "pickup"), "pickup")},
    "ex3": {"bending": ((True, False), False),
            "inertia": (("paper", "paper-components", "annulus"), "annulus"),
            "kinematics": (("exact", "paper"), "exact")},
    "ex4": {},
}
CASES = tuple(PAPER)


def option_sets(model):
    """Every combination of the model's option values."""
    names = [o.name for o in model.options]
    for combo in itertools.product(*(o.choices for o in model.options)):
        yield dict(zip(names, combo))


# -- import -------------------------------------------------------------------------------
def test_import_does_not_load_matplotlib_or_scipy():
    code = ("import sys, winchocp\n"
            "heavy = lambda: sorted({m.split('.')[0] for m in sys.modules} & {'matplotlib', 'scipy'})\n"
            "before = heavy()\n"
            "winchocp.simulate('ex1', t_end=1.0)\n"
            "print(before, heavy())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}, timeout=120)
    assert out.returncode == 0, out.stderr
    # neither on `import winchocp`, nor by a simulation (scipy is a test-only dependency)
    assert out.stdout.strip() == "[] []"


def test_public_names():
    for name in ("simulate", "simulate_many", "get_model", "MODELS", "Trajectory",
                 "EventRecord", "ParameterError", "IntegrationError", "InfeasibleError", "threshold",
                 "sweep", "optimize", "ThresholdResult", "OptimalResult", "clear_caches"):
        assert name in winchocp.__all__ and hasattr(winchocp, name)
    for name in winchocp.__all__:  # every public name is documented
        obj = getattr(winchocp, name)
        if callable(obj):
            assert obj.__doc__ and len(obj.__doc__.strip()) > 20, name
    assert issubclass(ParameterError, ValueError)
    assert issubclass(winchocp.InfeasibleError, ValueError)
    assert set(MODELS) == set(CASES)


# -- declarations ---------------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_parameters_documented_and_defaults_valid(case):
    model = get_model(case)
    assert {p.name for p in model.parameters} == NAMES[case]
    for p in model.parameters:
        assert isinstance(p.unit, str) and p.unit.strip(), p.name
        assert isinstance(p.description, str) and len(p.description.strip()) > 5, p.name
        assert math.isfinite(p.default), p.name
        assert p.check(p.default) == p.default, p.name  # default inside its own range
        assert p.name in p.allowed or p.unit in p.allowed
    for o in model.options:
        assert o.description.strip() and o.default in o.choices
    values, options = model.resolve({})  # the defaults satisfy the cross-checks too
    assert values == {p.name: p.default for p in model.parameters}


@pytest.mark.parametrize("case", CASES)
def test_defaults_are_the_papers_data(case):
    model = get_model(case)
    defaults = model.defaults()
    expected = {"g": 9.81, "x0": 0.0, "v0": 0.0, **PAPER[case]}
    for name, value in expected.items():
        assert defaults[name] == pytest.approx(value, rel=0, abs=1e-15), name
    assert {k: v[1] for k, v in OPTIONS[case].items()} == {o.name: o.default for o in model.options}
    assert {k: v[0] for k, v in OPTIONS[case].items()} == {o.name: tuple(o.choices) for o in model.options}
    assert model.t_end > 0


@pytest.mark.parametrize("alias, case", [("circumferential", "ex1"), ("ground", "ex2"),
                                         ("radial", "ex3"), ("regulated", "ex4"),
                                         ("EX3", "ex3"), (" Regulated ", "ex4")])
def test_aliases_resolve(alias, case):
    assert get_model(alias) is MODELS[case]
    assert get_model(MODELS[case]) is MODELS[case]


def test_alias_accepted_by_simulate():
    tr = simulate("regulated", t_end=0.5)
    assert tr.case == "ex4" and tr.status == "t_end"


# -- unknown names -------------------------------------------------------------------------------
@pytest.mark.parametrize("call, name, suggestion", [
    (lambda: get_model("radail"), "radail", "radial"),
    (lambda: get_model("circumferntial"), "circumferntial", "circumferential"),
    (lambda: simulate("regulatd"), "regulatd", "regulated"),
    (lambda: simulate("ex1", {"Mbb": 5}), "Mbb", "Mb"),
    (lambda: simulate("ex1", {"x_0": 1}), "x_0", "x0"),
    (lambda: simulate("ex2", {"hh": 5}), "hh", "h"),
    (lambda: simulate("ex3", {"bendng": False}), "bendng", "bending"),
    (lambda: simulate("ex3", {"inertai": "paper"}), "inertai", "inertia"),
    (lambda: simulate("ex4", {"alpah": 0.1}), "alpah", "alpha"),
    (lambda: get_model("ex1").resolve({"differentiate_inertai": True}), "differentiate_inertai",
     "differentiate_inertia"),
    (lambda: get_model("ex2").dae({"flx": "paper"}), "flx", "flux"),
    (lambda: simulate_many("ex1", [{}, {"mm": 3}]), "mm", "m"),
    # a name that differs only in case is the suggestion
    (lambda: simulate("ex1", {"MB": 5}), "MB", "Mb"), (lambda: simulate("ex1", {"mb": 5}), "mb", "Mb"),
])
def test_unknown_names_suggest_the_closest(call, name, suggestion):
    with pytest.raises(ParameterError) as info:
        call()
    err = info.value
    assert isinstance(err, ValueError)
    assert err.name == name
    msg = str(err)
    assert name in msg and f"did you mean '{suggestion}'" in msg
    assert "\n" not in msg


def test_parameter_of_another_case_is_unknown():
    with pytest.raises(ParameterError, match=r"gr.*did you mean 'r'"):
        simulate("ex1", {"gr": 0.02})


# -- the bad-input table ------------------------------------------------------------------------------
BAD = [
    ("ex1", {"l": 0}, {}, "l"), ("ex1", {"l": -20}, {}, "l"),
    ("ex1", {"m": 0}, {}, "m"), ("ex3", {"m": -1}, {}, "m"),
    ("ex1", {"Mb": 0}, {}, "Mb"), ("ex4", {"Mb": -10}, {}, "Mb"),
    ("ex1", {"r": 0}, {}, "r"), ("ex2", {"r": -0.25}, {}, "r"),
    ("ex3", {"r0": 0}, {}, "r0"), ("ex4", {"r0": -0.1}, {}, "r0"),
    ("ex3", {"gr": 0}, {}, "gr"), ("ex3", {"gr": -0.02}, {}, "gr"),
    ("ex2", {"h": 0}, {}, "h"), ("ex2", {"h": -5}, {}, "h"),
    ("ex2", {"h": 80}, {}, "h"), ("ex2", {"h": 100}, {}, "h"), ("ex2", {"l": 15}, {}, "h"),
    ("ex1", {"x0": -0.1}, {}, "x0"), ("ex1", {"x0": 20.5}, {}, "x0"),
    ("ex2", {"x0": 81}, {}, "x0"), ("ex4", {"x0": 5, "l": 4}, {}, "x0"),
    ("ex1", {"M": math.nan}, {}, "M"), ("ex1", {"M": math.inf}, {}, "M"),
    ("ex1", {"M": -math.inf}, {}, "M"), ("ex2", {"l": math.inf}, {}, "l"),
    ("ex3", {"m": math.nan}, {}, "m"), ("ex4", {"alpha": math.inf}, {}, "alpha"),
    ("ex1", {"v0": math.nan}, {}, "v0"), ("ex1", {"M": "fifty"}, {}, "M"),
    ("ex1", {"v0": 1e200}, {}, "v0"), ("ex3", {"v0": -3e8}, {}, "v0"),  # faster than light
    ("ex1", {"M": None}, {}, "M"),
    ("ex1", {"differentiate_inertia": "yes"}, {}, "differentiate_inertia"),
    ("ex1", {"differentiate_inertia": 1}, {}, "differentiate_inertia"),
    ("ex2", {"flux": "fast"}, {}, "flux"), ("ex3", {"bending": "maybe"}, {}, "bending"),
    ("ex3", {"inertia": "anulus"}, {}, "inertia"),
    ("ex1", {}, {"t_end": 0}, "t_end"), ("ex1", {}, {"t_end": -1}, "t_end"),
    ("ex1", {}, {"t_end": math.nan}, "t_end"), ("ex1", {}, {"t_end": math.inf}, "t_end"),
    ("ex1", {}, {"rtol": 0}, "rtol"), ("ex1", {}, {"rtol": 1}, "rtol"),
    ("ex1", {}, {"rtol": -1e-8}, "rtol"), ("ex1", {}, {"rtol": math.nan}, "rtol"),
    ("ex1", {}, {"atol": 0}, "atol"), ("ex1", {}, {"atol": 1.5}, "atol"),
    ("ex1", {}, {"atol": "tiny"}, "atol"),
    ("ex1", {}, {"method": "rk4"}, "method"), ("ex1", {}, {"method": None}, "method"),
    ("ex1", {}, {"n_points": 1}, "n_points"),
    ("ex1", [("M", 50)], {}, "params"), ("ex1", "M=50", {}, "params"),
    ("ex1", {}, {"t_end": True}, "t_end"), ("ex1", {}, {"rtol": True}, "rtol"),
    ("ex1", {}, {"atol": 1e-200}, "atol"),  # IDAS never returned (found by a final check)
    # found by an independent audit: a string t_end was read as a number, a billion output
    # points were allocated (14 GB and counting), an infinite torque break was blamed on t_end
    ("ex1", {}, {"t_end": "5"}, "t_end"), ("ex1", {}, {"rtol": "1e-8"}, "rtol"),
    ("ex1", {}, {"n_points": 10**9}, "n_points"),
    ("ex1", {}, {"torque": ([0.0, math.inf], [50.0])}, "torque"),
]


@pytest.mark.parametrize("case, params, kwargs, name", BAD,
                         ids=[f"{c}-{n}-{i}" for i, (c, _, _, n) in enumerate(BAD)])
def test_bad_input_names_the_parameter(case, params, kwargs, name):
    with pytest.raises(ParameterError) as info:
        simulate(case, params, **kwargs)
    err = info.value
    assert err.name == name
    assert str(err).startswith(f"{name}: ") and "\n" not in str(err)
    assert err.allowed  # says what is allowed


def test_option_values_are_not_case_sensitive():
    assert simulate("ex2", {"flux": "PICKUP"}, method="cvodes").options == {"flux": "pickup"}
    assert get_model("ex3").resolve({"inertia": "Annulus", "bending": "FALSE"})[1] == {
        "inertia": "annulus", "bending": False, "kinematics": "exact"}


def test_bad_option_value_lists_the_choices():
    with pytest.raises(ParameterError) as info:
        simulate("ex3", {"inertia": "anulus"})
    for choice in ("paper", "paper-components", "annulus"):
        assert choice in str(info.value)


@pytest.mark.parametrize("value", ["50", " 5 ", "1_000", None, [50]])
def test_a_string_is_not_a_number(value):
    """float("1_000") == 1000: strings were converted quietly (an audit); the CLI turns
    `--set M=50` into a number itself."""
    with pytest.raises(ParameterError, match="is not a number") as info:
        get_model("ex1").resolve({"M": value})
    assert info.value.name == "M"


@pytest.mark.parametrize("value", [True, False])
def test_boolean_is_not_a_number(value):
    # `--set M=true` reaches the API as M=True; float(True) == 1.0 must not be accepted as a
    # torque of 1 N m (nor False as 0): booleans are option values, not numbers.
    with pytest.raises(ParameterError) as info:
        get_model("ex1").resolve({"M": value})
    assert info.value.name == "M"


def test_valid_edge_values_are_accepted():
    values, _ = get_model("ex1").resolve({"x0": 0, "M": np.int64(50), "v0": np.float32(-1.0)})
    assert values["M"] == 50.0 and values["v0"] == -1.0
    values, _ = get_model("ex1").resolve({"x0": 20})  # x0 = l is on the rope
    assert values["x0"] == 20.0
    values, _ = get_model("ex4").resolve({"alpha": 0})  # alpha >= 0
    assert values["alpha"] == 0.0
    _, options = get_model("ex1").resolve({"differentiate_inertia": "TRUE"})
    assert options["differentiate_inertia"] is True


# -- results -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def traj():
    return simulate("ex2")  # two phases, two events


def test_trajectory_is_frozen(traj):
    assert dataclasses.is_dataclass(Trajectory) and Trajectory.__dataclass_params__.frozen
    assert EventRecord.__dataclass_params__.frozen
    with pytest.raises(dataclasses.FrozenInstanceError):
        traj.status = "changed"
    with pytest.raises(dataclasses.FrozenInstanceError):
        traj.events[0].t = 0.0
    for name in ("t", "x", "v", "S", "omega", "r", "ms", "mb", "a"):
        arr = getattr(traj, name)
        assert isinstance(arr, np.ndarray) and arr.shape == traj.t.shape, name


def _strict_loads(text):
    def no_constant(c):
        raise ValueError(f"non-standard JSON constant {c}")
    return json.loads(text, parse_constant=no_constant)


def test_trajectory_json_round_trip(traj):
    d = traj.to_dict()
    assert set(d) == {f.name for f in dataclasses.fields(Trajectory)}
    back = _strict_loads(traj.to_json())
    assert back == d
    assert _strict_loads(json.dumps(d)) == d
    np.testing.assert_array_equal(np.asarray(back["t"]), traj.t)
    np.testing.assert_array_equal(np.asarray(back["S"]), traj.S)
    assert [e["name"] for e in back["events"]] == [e.name for e in traj.events] == \
        ["ground_cleared", "fully_wound"]
    assert back["events"][1] == {"name": "fully_wound", "t": traj.t_final, "x": traj.final["x"],
                                 "v": traj.final["v"], "t_error": None}
    assert back["status"] == "fully_wound" and back["case"] == "ex2"
    assert back["energy_balance_error"] is None
    assert isinstance(back["stats"], dict) and back["stats"]["steps"] > 0
    assert _strict_loads(traj.to_json(indent=2)) == d


def test_report_json_round_trip(traj):
    rep = traj.report()
    assert _strict_loads(json.dumps(rep)) == rep
    assert rep["final"] == traj.final and rep["t_final"] == traj.t_final


# -- the DAEs -----------------------------------------------------------------------------------
ALL_DAES = [(case, opts) for case in CASES for opts in option_sets(get_model(case))]


def _names(vec):
    return [str(vec[i]) for i in range(vec.numel())]


@pytest.mark.parametrize("case, opts", ALL_DAES, ids=[f"{c}-{o}" for c, o in ALL_DAES])
def test_dae_structure(case, opts):
    model = get_model(case)
    dae = model.dae(opts)
    d = dae.dict()
    assert set(d) == {"t", "x", "z", "p", "ode", "alg"}
    # S is the only algebraic variable
    assert d["z"].numel() == 1 and d["z"].is_symbolic() and _names(d["z"]) == ["S"]
    assert d["alg"].numel() == 1 and ca.depends_on(d["alg"], d["z"])
    assert _names(d["x"]) == ["x", "v"]
    # every physical parameter, M included, is a symbol of p
    physical = {p.name for p in model.parameters} - {"x0", "v0"}
    assert set(model.physical) == physical and "M" in physical
    p_names = _names(d["p"])
    assert all(d["p"][i].is_symbolic() for i in range(d["p"].numel()))
    assert set(p_names) == physical | {"mode"} and len(p_names) == len(set(p_names))
    assert tuple(p_names) == dae.p_names
    both = ca.vertcat(d["ode"], d["alg"])
    for name in ("M", "m", "l", "Mb", "g"):
        assert ca.depends_on(both, d["p"][p_names.index(name)]), name
    # the ODE form has no algebraic variable
    e = dae.dict(explicit=True)
    assert "z" not in e and "alg" not in e
    assert not ca.depends_on(e["ode"], d["z"])


def _random_point(case, rng):
    """A random valid parameter set (dict by name), state and time."""
    l = rng.uniform(5, 100)
    p = dict(M=rng.uniform(0, 150), l=l, m=rng.uniform(2, 100), Mb=rng.uniform(1, 30),
             g=rng.uniform(9.7, 9.9), r=rng.uniform(0.05, 0.6), r0=rng.uniform(0.05, 0.6),
             h=rng.uniform(0.05, 0.95) * l, gr=rng.uniform(0.002, 0.06), alpha=rng.uniform(0, 0.3),
             mode=float(rng.integers(0, 2)) if case == "ex2" else 0.0, phi_w=rng.uniform(0, 6.28))
    x = np.array([rng.uniform(0, l), rng.uniform(-8, 8)])
    return p, x, rng.uniform(0, 15)


@pytest.mark.parametrize("case, opts", ALL_DAES, ids=[f"{c}-{o}" for c, o in ALL_DAES])
def test_ode_form_is_the_dae_with_S_eliminated(case, opts):
    dae = get_model(case).dae(opts)
    d, e = dae.dict(), dae.dict(explicit=True)
    f_dae = ca.Function("f_dae", [d["t"], d["x"], d["z"], d["p"]], [d["ode"], d["alg"]])
    f_ode = ca.Function("f_ode", [e["t"], e["x"], e["p"]], [e["ode"]])
    rng = np.random.default_rng(zlib.crc32(f"{case}{sorted(opts.items())}".encode()))
    for _ in range(25):
        pdict, x, t = _random_point(case, rng)
        p = [pdict[n] for n in dae.p_names]
        # solve 0 = alg(S) independently: alg is linear in S (checked at a third point)
        g0 = float(f_dae(t, x, 0.0, p)[1])
        g1 = float(f_dae(t, x, 1.0, p)[1])
        s_star = -g0 / (g1 - g0)
        g2 = float(f_dae(t, x, 1000.0, p)[1])
        assert g2 == pytest.approx(g0 + 1000.0 * (g1 - g0), rel=1e-9, abs=1e-9)
        assert g1 - g0 > 0  # d(alg)/dS > 0: index 1
        ode_dae, alg = f_dae(t, x, s_star, p)
        assert abs(float(alg)) <= 1e-9 * max(1.0, abs(s_star))
        ode_dae = np.asarray(ode_dae).ravel()
        ode_exp = np.asarray(f_ode(t, x, p)).ravel()
        scale = max(1.0, np.max(np.abs(ode_dae)))
        np.testing.assert_allclose(ode_exp, ode_dae, rtol=1e-10, atol=1e-10 * scale)
        assert ode_exp[0] == x[1]  # x' = v


def test_case4_closed_form_acceleration():
    """Independent check of one DAE: in case 4 the Coriolis terms cancel and
    (Mb + m) r(t) a = M - ms g r(t) (docs/model.md, eq. 3.33)."""
    dae = get_model("ex4").dae()
    rng = np.random.default_rng(7)
    f = dae.acceleration_function
    for _ in range(10):
        pdict, x, t = _random_point("ex4", rng)
        r = pdict["r0"] + pdict["alpha"] * t
        ms = pdict["m"] * (1 - x[0] / pdict["l"])
        a = (pdict["M"] - ms * pdict["g"] * r) / ((pdict["Mb"] + pdict["m"]) * r)
        got = float(f(t, x, 0.0, [pdict[n] for n in dae.p_names]))
        assert got == pytest.approx(a, rel=1e-11, abs=1e-11)


# -- failures ------------------------------------------------------------------------------
def test_integrator_failure_is_an_integration_error():
    """An integrator failure must surface as IntegrationError (time and reason in the message,
    partial trajectory attached) or not at all.  IDAS at rtol=1e-12, atol=1e-14 on case 4
    fails while locating fully_wound; the SUNDIALS RuntimeError currently escapes raw."""
    try:
        tr = simulate("ex4", rtol=1e-12, atol=1e-14)
    except IntegrationError as err:
        assert "t =" in str(err) and err.result is not None and err.result.t.size > 1
    else:
        assert tr.status == "fully_wound"


def test_errors_pickle():
    """Errors raised in a worker process travel back to the parent intact."""
    import pickle
    from winchocp.errors import InfeasibleError, IntegrationError
    for err in (ParameterError("M", "is negative", "M > 0"), InfeasibleError("T", "too short"),
                IntegrationError("IDAS failed", 1.5, None)):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err) and str(back) == str(err)
        assert getattr(back, "name", None) == getattr(err, "name", None)
        assert getattr(back, "t", None) == getattr(err, "t", None)



# -- found by an audit of the API (each raised a raw error, or was accepted silently) --------
@pytest.mark.parametrize("call, name", [
    (lambda: simulate("ex1", torque={}), "torque"),
    (lambda: simulate("ex1", torque=([0, 1], ["50"])), "torque"),   # a string is no torque
    (lambda: simulate("ex1", torque=([0, 1], [True])), "torque"),
    (lambda: simulate_many("ex1", None), "param_sets"),
    (lambda: simulate_many("ex1", 5), "param_sets"),
    (lambda: winchocp.optimize("ex1", params="Mmax=80"), "params"),
    (lambda: winchocp.optimize("ex1", bounds="v_max"), "bounds"),
    (lambda: winchocp.optimize("ex1", params={"Mmax": 1e300}), "Mmax"),   # OverflowError before
    (lambda: winchocp.optimize("ex1", intervals=10**5), "intervals"),   # 10**6 ran out of memory
    (lambda: winchocp.optimize("ex1", refine="no"), "refine"),
    (lambda: winchocp.optimize("ex1", verify_result="yes"), "verify_result"),
    (lambda: get_model("ex3").dae("bending"), "options"),
    (lambda: simulate("ex1", {"M": 1e250}, raise_on_failure="false"), "raise_on_failure"),
    (lambda: winchocp.threshold("ex3", verify="false"), "verify"),
    (lambda: winchocp.threshold("ex3", atol=0.0), "atol"),   # CVODES refused it: CV_ILL_INPUT
    (lambda: winchocp.threshold("ex3", options={"gr": 0.044}), "gr"),   # a parameter, not an option
    (lambda: winchocp.threshold("ex3", start=winchocp.threshold("ex1")), "start"),
    (lambda: simulate_many("ex1", [{"M": 50}, {"M": "x"}]), "M"),
])
def test_bad_arguments_raise_a_named_parameter_error(call, name):
    with pytest.raises(ParameterError) as info:
        call()
    assert info.value.name == name


def test_a_bad_entry_of_a_batch_is_named_by_its_index():
    with pytest.raises(ParameterError, match=r"param_sets\[1\]"):
        simulate_many("ex1", [{"M": 50}, {"M": -1, "m": -2}])


def test_numpy_scalars_count_as_what_they_hold():
    res = winchocp.threshold("ex3", {"bending": np.False_}, rtol=np.float32(1e-10), max_torque=np.float32(60),
                             grid=np.int64(101), verify=np.True_)
    assert res.status == "verified" and res.options["bending"] is False
    runs = simulate_many("ex1", [{"M": 50.0 + k} for k in range(4)], method="cvodes", workers=np.int64(1))
    assert all(r.status == "fully_wound" for r in runs)


def test_a_torque_schedule_is_what_params_M_reports():
    """A one-value schedule replaces M: the result said M = 60 while the drum got 50 N m."""
    tr = simulate("ex1", {"M": 60}, torque=([0, 1], [50]))
    assert tr.params["M"] == 50.0
    assert simulate("ex1", torque=([0, 1, 2], [50, 55])).params["M"] is None


def test_results_are_frozen_down_to_their_numbers():
    tr = simulate("ex1", {"M": 50}, method="cvodes", t_end=2)
    for arr in (tr.x, tr.t, tr.S, tr.extra["work"]):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 1.0
    opt = winchocp.optimize("ex1", intervals=20, refine=False, verify_result=False)
    with pytest.raises(ValueError, match="read-only"):
        opt.M[:] = 0.0
    assert np.all(np.abs(opt.torque_schedule()[1]) <= 80.0 + 1e-9)


def test_optimize_twice_gives_the_same_answer():
    """A repeated call restarted IPOPT from the previous solution and wandered within the
    tolerance (case 1 effort: 7774.896288 then 7774.896325); now the cached solution of the
    identical problem on the identical mesh is the answer."""
    a = winchocp.optimize("ex1", "effort", intervals=40, params={"T": 8.0})
    b = winchocp.optimize("ex1", "effort", intervals=40, params={"T": 8.0})
    assert b.objective_value == a.objective_value and np.array_equal(a.M, b.M) and b.status == a.status
    assert b.iterations == 0


def test_objective_and_control_names_in_any_letter_case():
    res = winchocp.optimize("ex1", "TIME", intervals=20, refine=False, verify_result=False, control="Constant")
    assert res.objective == "time"


@pytest.mark.parametrize("value", [np.array(50.0), np.float32(50.0), np.int64(50)])
def test_real_numbers_of_other_types_are_numbers(value):
    """What float() takes, strings and bools aside (a review: 0-d arrays, fractions and
    CasADi DMs were refused by a first, stricter version)."""
    import fractions

    import casadi

    for v in (value, fractions.Fraction(50), casadi.DM(50)):
        assert get_model("ex1").resolve({"M": v})[0]["M"] == 50.0
    tr = simulate("ex1", {"M": value}, method="cvodes", t_end=np.array(2.0), rtol=np.array(1e-10))
    assert tr.t_final == 2.0


def test_a_huge_integer_is_refused_by_name_not_with_overflow_error():
    with pytest.raises(ParameterError, match=r"M: 1000.*\.\.\. is not a number"):
        simulate("ex1", {"M": 10**400})
    with pytest.raises(ParameterError, match="t_end"):
        simulate("ex1", t_end=10**400)


def test_flags_take_bools_and_0_or_1_only():
    assert simulate("ex1", t_end=1, raise_on_failure=0).status == "t_end"
    for bad in (None, "false", [True], 2):
        with pytest.raises(ParameterError, match="raise_on_failure"):
            simulate("ex1", t_end=1, raise_on_failure=bad)


def test_results_stay_read_only_through_pickle_and_deepcopy():
    import copy
    import pickle

    tr = simulate("ex1", method="cvodes", t_end=1)
    for other in (pickle.loads(pickle.dumps(tr)), copy.deepcopy(tr)):
        assert not other.x.flags.writeable and np.array_equal(other.x, tr.x)


def test_first_mesh_may_exceed_the_refinement_cap_but_not_the_absolute_one():
    res = winchocp.optimize("ex1", intervals=40, max_intervals=20, refine=False, verify_result=False)
    assert res.mesh.intervals == 40
    with pytest.raises(ParameterError, match="intervals"):
        winchocp.optimize("ex1", intervals=10**6)


def test_sample_refuses_strings_as_times():
    res = winchocp.optimize("ex1", intervals=20, refine=False, verify_result=False)
    with pytest.raises(ParameterError) as info:
        res.sample("x", "1.0")
    assert info.value.name == "t"


@pytest.mark.parametrize("case, params", [("ex3", {"g": 1e30}), ("ex2", {"r": 1e300}), ("ex4", {"m": 1e30})])
def test_optimize_at_values_beyond_double_precision_is_refused_by_name(case, params):
    """A scan of every parameter at 1e-300 .. 1e300 found ZeroDivisionError here: da/dM
    vanished in round-off (the holding torque M = -a / (da/dM))."""
    from winchocp import InfeasibleError

    with pytest.raises(InfeasibleError) as info:
        winchocp.optimize(case, params=params, intervals=20, refine=False, verify_result=False)
    assert info.value.name == "Mmax" and "double precision" in str(info.value)
