"""Sensitivities of the optimum (``optimize(..., sensitivities=True)``) and the honest status.

References, independent of the package:

- case 1 ``time``: the optimum in closed form for every parameter (below), differentiated
  by complex steps (exact to rounding).  From the paper's case-1 equation (3.6),
  (m + Mb/2) r a = M - r ms g with ms = m (1 - x/l), full torque gives x'' = c + K x, so
  u = x + c/K grows as u'' = K u with v^2 - K u^2 constant; then the rope is braked on the
  boundary arc S/ms = taut_margin, a = taut_margin - g, a constant deceleration b to rest
  at the target.  The switch u1 is the root of a quadratic and the full-torque time a
  logarithm: T = t1 + v1 / b;
- every other case and objective: central finite differences of re-solves (one-sided, of
  second order, where the parameter's range ends at its value: x0 = 0, v0 = 0, taut_margin
  = 0, target = l).  The full check, every parameter of every case and objective, is
  ``benchmarks/check_sensitivities.py``; here a few representative ones.
"""
from __future__ import annotations

import cmath
import json
import math

import numpy as np
import pytest

from winchocp import get_model, optimize
from winchocp.errors import ParameterError
from winchocp.ocp.sensitivity import PROBLEM_PARAMETERS, parameter_names

PAPER_CASE1 = dict(l=20.0, m=20.0, Mb=10.0, r=0.25, g=9.81, x0=0.0, v0=0.0, Mmax=80.0,
                   taut_margin=0.0)


def case1_minimum_time(l, m, Mb, r, g, x0, v0, Mmax, taut_margin, target=None):
    """The time-optimal hoist of case 1 (s) in closed form (see the module doc); analytic in
    every argument, so complex arguments give complex-step derivatives."""
    target = l if target is None else target
    ME = m + Mb / 2
    K = g * (m / l) / ME               # x'' = c + K x at constant torque
    c = Mmax / (r * ME) - g * m / ME
    b = g - taut_margin                # the deceleration on the boundary arc
    sK = cmath.sqrt(K)
    u0 = x0 + c / K
    E = v0 * v0 - K * u0 * u0
    u1 = (-b + cmath.sqrt(b * b - K * E + 2 * b * K * (target + c / K))) / K
    v1 = cmath.sqrt(2 * b * (target - (u1 - c / K)))
    t1 = cmath.log((u1 + v1 / sK) / (u0 + v0 / sK)) / sK
    return t1 + v1 / b


def case1_time_derivative(name: str, **values) -> float:
    """d T*/d name of :func:`case1_minimum_time` by a complex step."""
    args = dict(PAPER_CASE1, **values)
    if name == "target":
        args.setdefault("target", args["l"])
    h = 1e-30 * max(abs(args[name]), 1.0)
    args[name] = args[name] + 1j * h
    return case1_minimum_time(**args).imag / h


def test_the_closed_form_is_the_known_case1_optimum():
    """3.3344569606 s at the paper's data (tests/test_optimize.py: a 1-D root), and the
    braking arc needs a torque within the bound (else the structure would differ)."""
    assert abs(case1_minimum_time(**PAPER_CASE1).real - 3.3344569606) < 1e-9
    p = PAPER_CASE1
    brake = p["r"] * ((p["m"] + p["Mb"] / 2) * (p["taut_margin"] - p["g"]) + p["m"] * p["g"])
    assert abs(brake) < p["Mmax"]


def test_case1_time_sensitivities_match_the_closed_form():
    """Every parameter of case 1 ``time``; the target not given moves with l (so d/dl is
    the closed form's derivative with target = l, and d/dtarget the one with l held)."""
    res = optimize("ex1", "time", sensitivities=True)
    assert res.status == "optimal"
    model = [p.name for p in get_model("ex1").parameters if p.name != "M"]
    assert list(res.sensitivities) == model + ["Mmax", "target", "taut_margin"]
    worst = 0.0
    for name, value in res.sensitivities.items():
        if name not in PAPER_CASE1 and name != "target":   # a parameter the default equations do not hold
            assert value == 0.0, name
            continue
        ref = case1_time_derivative(name)
        worst = max(worst, abs(value - ref) / abs(ref))
        assert abs(value - ref) <= 1e-6 * abs(ref), (name, value, ref)
    assert worst < 1e-7   # measured: 2.0e-9
    assert res.sensitivity_units["Mmax"] == "s per N m" and res.sensitivity_units["g"] == "s per m/s^2"


def test_case1_time_sensitivities_away_from_the_defaults():
    """At a margin, another bound, a start above 0 and a target below l (each derivative
    then two-sided in the problem as well)."""
    values = dict(taut_margin=1.0, Mmax=95.0, x0=2.0, target=15.0)
    res = optimize("ex1", "time", params=values, sensitivities=True)
    assert res.status == "optimal" and [a[0] for a in res.arcs] == ["upper", "taut"]
    for name in ("l", "r", "x0", "target", "taut_margin", "Mmax"):
        ref = case1_time_derivative(name, **values)
        assert abs(res.sensitivities[name] - ref) <= 1e-6 * abs(ref), (name, res.sensitivities[name], ref)


def _resolved(case, objective, params, name, value, **kw):
    out = optimize(case, objective, params=dict(params, **{name: value}), **kw)
    assert out.status == "optimal", (name, value, out.message)
    return out.objective_value


def finite_difference(case, objective, name, base, params=None, side=0, rel=1e-3, **kw):
    """Central (side 0) or one-sided second-order (side +1 / -1) difference of re-solves."""
    params = dict(params or {})
    h = rel * max(abs(base), 1.0)
    if side == 0:
        return (_resolved(case, objective, params, name, base + h, **kw)
                - _resolved(case, objective, params, name, base - h, **kw)) / (2 * h)
    J = [_resolved(case, objective, params, name, base + side * k * h, **kw) for k in (0, 1, 2)]
    return side * (-3 * J[0] + 4 * J[1] - J[2]) / (2 * h)


def agrees(value, fd) -> bool:
    """The issue's criterion: 1e-4 relative or 1e-6 absolute."""
    return abs(value - fd) <= max(1e-4 * abs(fd), 1e-6)


#: representative parameters per case and objective: (name, side of the difference)
REPRESENTATIVE = [
    ("ex1", "effort", {}, [("Mmax", 0), ("T", 0)]),
    ("ex4", "peak", {}, [("T", 0), ("alpha", 0)]),
    ("ex2", "time", {}, [("h", 0), ("Mmax", 0)]),
    ("ex3", "time", {}, [("gr", 0)]),
    ("ex4", "time", {}, [("alpha", 0), ("r0", 0)]),
]


@pytest.mark.parametrize("case, objective, params, names", REPRESENTATIVE,
                         ids=[f"{c}-{o}" for c, o, _p, _n in REPRESENTATIVE])
def test_sensitivities_match_finite_differences_of_re_solves(case, objective, params, names):
    res = optimize(case, objective, params=params, sensitivities=True)
    assert res.status == "optimal"
    for name, side in names:
        base = res.params[name]
        fd = finite_difference(case, objective, name, base, params, side)
        assert agrees(res.sensitivities[name], fd), (name, res.sensitivities[name], fd)


def test_names_follow_the_problem():
    """``T`` for fixed-time objectives only, ``v_max``/``dM_max`` where given; the torque
    (the control) never; a new problem parameter is one entry of PROBLEM_PARAMETERS."""
    from winchocp.ocp.problem import build_problem

    time_names = parameter_names(build_problem("ex1", "time", {"v_max": 3.0}, None))
    effort_names = parameter_names(build_problem("ex1", "effort", {}, None))
    assert "T" not in time_names and "v_max" in time_names and "M" not in time_names
    assert "T" in effort_names and "v_max" not in effort_names and "dM_max" not in effort_names
    assert set(PROBLEM_PARAMETERS) <= set(__import__("winchocp").ocp.OCP_PARAMETERS)
    res = optimize("ex1", "time", params={"v_max": 3.0}, sensitivities=True)
    assert res.status == "optimal" and "speed" in [a[0] for a in res.arcs]
    # speed bound: one parameter on the boundary arc of the speed bound
    fd = finite_difference("ex1", "time", "v_max", 3.0)
    assert agrees(res.sensitivities["v_max"], fd), (res.sensitivities["v_max"], fd)


def test_without_the_request_there_are_none_and_the_json_is_unchanged():
    plain = optimize("ex1", "time")
    assert dict(plain.sensitivities) == {} and "sensitivities" not in plain.to_dict()
    asked = optimize("ex1", "time", sensitivities=True)
    data = json.loads(asked.to_json())
    assert list(data)[-1] == "sensitivities" and data["sensitivities"]["Mmax"] == asked.sensitivities["Mmax"]
    assert asked.objective_value == plain.objective_value
    with pytest.raises(TypeError):
        asked.sensitivities["Mmax"] = 0.0
    with pytest.raises(ParameterError, match="sensitivities"):
        optimize("ex1", "time", sensitivities="yes")


def test_sensitivities_of_a_failed_solve_are_nan(monkeypatch):
    from winchocp.ocp import sensitivity
    from winchocp.ocp.parts import Solution

    sol = Solution(status="Infeasible_Problem_Detected", success=False, iterations=0, solve_s=0.0,
                   objective=math.nan, arcs=[], w=np.zeros(0), lam_g=np.zeros(0), lam_x=np.zeros(0))
    from winchocp.ocp.problem import build_problem

    out = sensitivity.optimum_sensitivities(build_problem("ex1", "time", {}, None), None, sol, [])
    assert out and all(math.isnan(v) for v in out.values())


def test_a_failed_polish_falls_back_to_the_solves_multipliers_and_says_so(monkeypatch):
    """The polish (the barrier parameter driven to 1e-16) is what the derivatives use; where
    it fails they come from the solve's own multipliers (at mu = 1e-11: case 1 ``time``
    hardly differs) and the message says so.  The polish is a solve of the history."""
    from winchocp.ocp.transcription import Transcription

    res = optimize("ex1", "time", sensitivities=True)
    assert res.history[-1]["stage"] == "polish" and "polish" not in res.message
    monkeypatch.setattr(Transcription, "polish", lambda self, prob, fracs, sol: None)
    raw = optimize("ex1", "time", sensitivities=True)
    assert "polish failed" in raw.message and raw.status == "optimal"
    for name, value in res.sensitivities.items():
        assert abs(raw.sensitivities[name] - value) <= 1e-6 * abs(value), name


# ---------------------------------------------------------------------------------------
# the status: optimal means refined and re-simulated
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("objective, control, refine, verify, status, converged", [
    ("time", "linear", False, False, "unverified", False),
    ("effort", "constant", False, True, "unverified", False),   # (the re-simulation meets its tolerances)
    ("time", "constant", True, False, "unverified", True),
    ("time", "constant", True, True, "optimal", True),
])
def test_status_says_what_was_checked(objective, control, refine, verify, status, converged):
    """``optimal`` only where refined and re-simulated; what was skipped is in the message."""
    res = optimize("ex1", objective, control=control, refine=refine, verify_result=verify)
    assert (res.status, res.converged, res.success) == (status, converged, status == "optimal")
    assert ("refine=False" in res.message) == (not refine)
    assert ("verify_result=False" in res.message) == (not verify)


def test_a_failed_check_outranks_unverified():
    """refine=False with a re-simulation that misses state_tol: IPOPT's status, as before."""
    res = optimize("ex1", "effort", intervals=5, refine=False)
    assert res.status == "Solve_Succeeded" and not res.converged and "misses its tolerances" in res.message


def test_cli_unverified_is_exit_0_with_a_line_and_writes_its_files(capsys, tmp_path):
    from winchocp.cli import main

    assert main(["optimize", "ex1", "--no-verify", "--out", str(tmp_path), "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["status"] == "unverified"
    lines = [ln for ln in captured.err.splitlines() if ln.startswith("winchocp:")]
    assert len(lines) == 1 and "not verified" in lines[0] and "verify_result=False" not in lines[0]
    assert (tmp_path / "optimal_ex1_time.json").exists()
    assert main(["optimize", "ex1", "--objective", "effort", "--no-refine"]) == 0
    captured = capsys.readouterr()
    assert "unverified" in captured.out and "not refined" in captured.err


def test_cli_prints_the_sensitivities_with_units(capsys):
    from winchocp.cli import main

    assert main(["optimize", "ex1", "--sensitivities"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if "dT*/dMmax" in ln)
    assert line.rstrip().endswith("s per N m") and abs(float(line.split("=")[1].split()[0]) + 0.0288792) < 1e-6
    assert main(["optimize", "ex1", "--objective", "effort", "--sensitivities", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert "T" in data["sensitivities"] and data["status"] == "optimal"
