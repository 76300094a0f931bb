"""The result classes: one base (``success``, ``status``, ``message``, ``to_dict``, ``to_json``,
a one-line ``repr``), and :meth:`Trajectory.sample` against the scipy reference.

``sample`` between the output points is checked against the DOP853 dense output of
tests/reference.py (case 1: whose closed form gives the derivatives of x and v; case 2: the
stretch after its mode switch).  Each comparison asserts the error bound of the interpolant
on this grid -- its remainder term, with the derivatives of the reference, plus the grid
values' own error propagated through the interpolation weights -- and that this bound is
within 10x of the measured error (so that it is not a loose bound).
"""
from __future__ import annotations

import dataclasses
import json
import pickle

import numpy as np
import pytest

import reference as R
from winchocp import (OptimalResult, ParameterError, ThresholdResult, Trajectory, optimize, simulate,
                      threshold)
from winchocp.results import Result
from winchocp.results.optimal import JSON_FIELDS
from winchocp.results.trajectory import ARRAY_FIELDS

#: the error of the DOP853 reference itself (rtol 1e-12, atol 1e-14; x <= 20 m, S <= 300 N)
REF_ERROR = {"x": 1e-10, "v": 1e-10, "S": 1e-8, "a": 1e-10, "omega": 1e-9, "taut": 1e-10,
             "ms": 1e-10, "mb": 1e-10}


@pytest.fixture(scope="module")
def case1():
    return simulate("ex1"), R.cached("ex1")


@pytest.fixture(scope="module")
def case2():
    return simulate("ex2"), R.cached("ex2")


def _reference_output(ref: R.RefResult, name: str, t: np.ndarray) -> np.ndarray:
    """Output ``name`` of the reference at times ``t`` (its hand-written formulas)."""
    x, v = ref.y(t)
    if name in ("x", "v"):
        return {"x": x, "v": v}[name]
    return R.reference_outputs(ref, t, x, v, ref.mode(t))[name]


def _second_derivative_max(ref, name, t0, t1, n=17, h=1e-4):
    """max |y''| over [t0, t1] (one array entry per interval), by central differences of the
    reference on n points of each interval (the stencil stays inside [t0 - h, t1 + h])."""
    s = np.linspace(0.0, 1.0, n)
    tt = (t0[:, None] + s[None, :] * (t1 - t0)[:, None]).ravel()
    y = [_reference_output(ref, name, tt + d) for d in (-h, 0.0, h)]
    return np.max(np.abs((y[0] - 2 * y[1] + y[2]) / h**2).reshape(t0.size, n), axis=1)


# -- Trajectory.sample ------------------------------------------------------------------------
def test_sample_gives_the_grid_values_at_the_grid_points(case1, case2):
    for tr in (case1[0], case2[0]):
        for name in ARRAY_FIELDS[1:] + tuple(tr.extra):
            grid = tr.extra[name] if name in tr.extra else getattr(tr, name)
            got = tr.sample(name, tr.t)
            assert got.dtype == grid.dtype and np.array_equal(got, grid), (tr.case, name)
        k = len(tr.t) // 2
        assert tr.sample("x", float(tr.t[k])) == tr.x[k] and tr.sample("v", tr.t[-1]) == tr.v[-1]


def test_sample_x_and_v_between_the_points_of_case_1(case1):
    """Cubic Hermite: x with v, v with a.  Remainder |y''''| s^2 (1 - s)^2 h^4 / 24 with the
    closed form of case 1 (a = c + k^2 x: x'''' = k^2 a, v'''' = k^4 v, both growing with t,
    largest at the interval's right end); the grid errors (x and v against the reference)
    enter with the Hermite weights."""
    tr, ref = case1
    t = tr.t
    c, k2 = R.case1_constants()
    ex, ev, _ = R.state_errors(tr, ref)
    x_right = R.case1_x(t[1:])
    fourth = {"x": k2 * (c + k2 * x_right), "v": k2 * k2 * R.case1_v(t[1:])}
    data = {"x": (ex, ev), "v": (ev, np.abs(tr.a - _reference_output(ref, "a", t)))}
    for s in (0.5, 0.3, 0.85):
        h = np.diff(t)
        tm = t[:-1] + s * h
        w0, w1 = (1 + 2 * s) * (1 - s) ** 2, s * s * (3 - 2 * s)          # value weights
        d0, d1 = s * (1 - s) ** 2, s * s * (1 - s)                          # |slope weights|
        for name in ("x", "v"):
            err = np.abs(tr.sample(name, tm) - _reference_output(ref, name, tm))
            e, de = data[name]
            bound = (fourth[name] * s**2 * (1 - s) ** 2 * h**4 / 24
                     + w0 * e[:-1] + w1 * e[1:] + h * (d0 * de[:-1] + d1 * de[1:]) + REF_ERROR[name])
            assert np.all(err <= bound), (name, s, np.max(err / bound))
            assert bound.max() <= 10 * err.max(), (name, s, bound.max(), err.max())
    # the interpolant is fourth order: at the midpoints it is far closer than a straight line
    tm = t[:-1] + 0.5 * np.diff(t)
    line = 0.5 * (tr.x[:-1] + tr.x[1:])
    exact = _reference_output(ref, "x", tm)
    assert np.max(np.abs(tr.sample("x", tm) - exact)) < 1e-3 * np.max(np.abs(line - exact))


@pytest.mark.parametrize("name", ["S", "a", "omega", "taut", "ms", "mb"])
def test_sample_linear_outputs_between_the_points_of_case_1(case1, name):
    """Linear interpolation: remainder s (1 - s) h^2 max|y''| / 2 (y'' of the reference by
    central differences), plus the grid error at both ends."""
    tr, ref = case1
    t = tr.t
    grid_err = np.abs(getattr(tr, name) - _reference_output(ref, name, t))
    y2 = _second_derivative_max(ref, name, t[:-1], t[1:])
    for s in (0.5, 0.2):
        h = np.diff(t)
        tm = t[:-1] + s * h
        err = np.abs(tr.sample(name, tm) - _reference_output(ref, name, tm))
        # 1.01: the maximum of |y''| is taken on 17 points of each interval
        bound = (1.01 * s * (1 - s) * h**2 * y2 / 2 + (1 - s) * grid_err[:-1] + s * grid_err[1:]
                 + REF_ERROR[name])
        assert np.all(err <= bound), (name, s, np.max(err / bound))
        assert bound.max() <= 10 * err.max(), (name, s, bound.max(), err.max())


def test_sample_after_the_mode_switch_of_case_2(case2):
    """The switching point (ground_cleared) holds the values of the ground mode; on the
    stretch after it the hanging mode's: S, a and taut jump there (the momentum flux ends).
    The sample follows the line through the next two points (remainder
    |y''| |(t - t1)(t - t2)| / 2, grid errors weighted by the extrapolation), v the quadratic
    with the slope a at the right end (remainder |v'''| |(t - t0)(t - t1)^2| / 6)."""
    tr, ref = case2
    k = int(np.flatnonzero(np.diff(tr.mode))[0])
    t0, t1, t2 = tr.t[k:k + 3]
    assert tr.mode[k] == 0 and tr.mode[k + 1] == tr.mode[k + 2] == 1
    assert t0 == tr.event("ground_cleared").t
    t_ref_switch = ref.event("ground_cleared")[1]
    s = np.array([0.05, 0.25, 0.5, 0.75, 0.95])
    tm = t0 + s * (t1 - t0)
    assert np.all(tm > t_ref_switch + 1e-3) and np.all(ref.mode(tm) == 1)
    assert np.array_equal(tr.sample("mode", tm), np.ones(s.size, dtype=int))
    grid = np.array([t0, t1, t2])
    for name in ("S", "a", "taut"):
        jump = abs(getattr(tr, name)[k] - _reference_output(ref, name, np.array([t0 + 1e-6]))[0])
        err = np.abs(tr.sample(name, tm) - _reference_output(ref, name, tm))
        e1, e2 = np.abs(getattr(tr, name)[k + 1:k + 3] - _reference_output(ref, name, grid[1:]))
        y2 = _second_derivative_max(ref, name, np.array([t_ref_switch + 2e-4]), np.array([t2]))[0]
        l1, l2 = np.abs((tm - t2) / (t1 - t2)), np.abs((tm - t1) / (t2 - t1))
        bound = y2 * np.abs((tm - t1) * (tm - t2)) / 2 + l1 * e1 + l2 * e2 + REF_ERROR[name]
        assert np.all(err <= bound), (name, np.max(err / bound))
        assert bound.max() <= 10 * err.max(), (name, bound.max(), err.max())
        assert bound.max() < 1e-2 * jump, (name, bound.max(), jump)
    # v: v''' = a'' of the hanging mode, by differences of the reference's a
    a2 = _second_derivative_max(ref, "a", np.array([t_ref_switch + 2e-4]), np.array([t1]))[0]
    ev = np.abs(tr.v[k:k + 2] - _reference_output(ref, "v", grid[:2]))
    ea = abs(tr.a[k + 1] - _reference_output(ref, "a", grid[1:2])[0])
    err = np.abs(tr.sample("v", tm) - _reference_output(ref, "v", tm))
    bound = a2 * np.abs((tm - t0) * (tm - t1) ** 2) / 6 + 2 * ev.max() + (t1 - t0) * ea + REF_ERROR["v"]
    assert np.all(err <= bound), np.max(err / bound)


def test_sample_arguments(case1):
    tr, _ = case1
    t_mid = 0.5 * tr.t_final
    assert isinstance(tr.sample("S", t_mid), float) and isinstance(tr.sample("mode", t_mid), int)
    assert tr.sample("x", 3) == tr.sample("x", 3.0)                    # an int is a time
    grid = np.linspace(0.0, tr.t_final, 6).reshape(2, 3)
    assert tr.sample("work", grid).shape == (2, 3)
    np.testing.assert_array_equal(tr.sample("v", grid).ravel(), tr.sample("v", grid.ravel()))
    for bad in (-1e-9, tr.t_final * (1 + 1e-12), np.nan, np.inf, [0.0, np.nan], "1.0", [1.0, "2"]):
        with pytest.raises(ParameterError) as info:
            tr.sample("x", bad)
        assert info.value.name == "t"
    with pytest.raises(ParameterError) as info:
        tr.sample("tension", 1.0)
    assert "kinetic" in info.value.allowed and "ms" in info.value.allowed and "work" in info.value.allowed
    with pytest.raises(ParameterError, match="did you mean 'omega'"):
        tr.sample("Omega", 1.0)
    with pytest.raises(ParameterError):
        tr.sample("t", 1.0)


# -- the shared base ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def results(case1):
    return case1[0], threshold("ex1"), optimize("ex1", objective="time")


def test_every_result_shares_the_base(results):
    for res in results:
        assert isinstance(res, Result)
        assert isinstance(res.success, bool) and isinstance(res.status, str) and isinstance(res.message, str)
        assert not hasattr(res, "ok")
        text = repr(res)
        assert "\n" not in text and len(text) < 200, text
        assert text.startswith(f"<{type(res).__name__} ex1: {res.status},") and "array(" not in text
        assert str(res) == text
        d = res.to_dict()
        assert json.loads(res.to_json()) == json.loads(json.dumps(d)) == json.loads(res.to_json(indent=2))
        back = pickle.loads(pickle.dumps(res))
        assert repr(back) == text
        arrays = [v for v in vars(back).values() if isinstance(v, np.ndarray)]
        assert arrays and not any(a.flags.writeable for a in arrays)
        with pytest.raises(dataclasses.FrozenInstanceError):
            res.status = "x"


def test_success_of_each_result(results):
    tr, th, opt = results
    assert tr.success and th.success and opt.success
    assert th.status == "verified" and opt.status == "optimal" and opt.converged
    failed = simulate("ex1", {"l": 1e-300}, raise_on_failure=False)
    assert failed.status == "failed" and not failed.success and "failed" in repr(failed)
    assert simulate("ex1", t_end=1.0).success                       # t_end is no failure
    unverified = threshold("ex1", verify=False)
    assert unverified.status == "unverified" and not unverified.success


def test_repr_names_what_matters(results):
    tr, th, opt = results
    assert repr(tr) == (f"<Trajectory ex1: fully_wound, t = {tr.t_final:.6g} s (idas), "
                        f"1 event (fully_wound), {tr.t.size} points>")
    assert f"M* = {th.threshold:.10g} N m (static)" in repr(th)
    assert f"objective time = {opt.objective_value:.10g}" in repr(opt)
    assert f"{opt.t.size} points" in repr(opt) and "1 switching time" in repr(opt)


def test_to_dict_of_each_result(results):
    tr, th, opt = results
    assert set(tr.to_dict()) == {f.name for f in dataclasses.fields(Trajectory)}
    assert tr.to_dict(trajectory=False) == tr.report()
    assert json.loads(tr.to_json(trajectory=False)) == tr.report()
    assert set(th.to_dict()) == {f.name for f in dataclasses.fields(ThresholdResult)}
    assert set(th.report()) <= set(th.to_dict())
    assert list(opt.to_dict()) == list(JSON_FIELDS)
    full = json.loads(opt.to_json(2, True))
    assert list(full)[:len(JSON_FIELDS)] == list(JSON_FIELDS) and full["t"] == opt.t.tolist()
    assert isinstance(opt, OptimalResult)
