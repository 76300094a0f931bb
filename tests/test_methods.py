"""The integration methods as objects (:mod:`winchocp.numerics.methods`), the one cached
integrator factory (:func:`winchocp.numerics.integrator`) and the capture of CasADi's and
SUNDIALS' messages on both of their routes (:func:`winchocp.numerics.captured_stderr`)."""
from __future__ import annotations

import math
import os
import pickle
import sys

import casadi as ca
import numpy as np
import pytest

import winchocp
import winchocp.simulation
from winchocp import caching
from winchocp.errors import ParameterError
from winchocp.numerics import CVODES, IDAS, METHODS, Method, captured_stderr, get_method, integrator


# -- get_method ------------------------------------------------------------------------------
@pytest.mark.parametrize("name, cls", [("idas", IDAS), ("cvodes", CVODES), ("IDAS", IDAS), ("CVodes", CVODES)])
def test_get_method_by_name_in_any_letter_case(name, cls):
    method = get_method(name)
    assert type(method) is cls and method.name == name.lower()


def test_get_method_returns_a_method_object_as_it_is():
    class Bdf(CVODES):
        pass
    for method in (IDAS(), CVODES(), Bdf()):
        assert get_method(method) is method
    assert Bdf() != CVODES() and IDAS() == IDAS() and hash(IDAS()) == hash(IDAS())


@pytest.mark.parametrize("bad, shown", [("rk4", "'rk4'"), ("IDAS ", "'idas '"), (None, "None"), (3, "3"),
                                        (b"idas", "b'idas'"), (IDAS, "<class")])
def test_get_method_refuses_anything_else(bad, shown):
    with pytest.raises(ParameterError) as info:
        get_method(bad)
    err = info.value
    assert err.name == "method" and err.allowed == "idas or cvodes"
    assert err.message.startswith(shown) and "not a known integrator" in err.message


def test_method_names_and_forms():
    assert METHODS == ("idas", "cvodes") == winchocp.simulation.METHODS
    assert [get_method(name).name for name in METHODS] == list(METHODS)
    assert IDAS().algebraic and not IDAS().explicit
    assert CVODES().explicit and not CVODES().algebraic
    assert pickle.loads(pickle.dumps(IDAS())) == IDAS()  # sent to worker processes


def test_method_options():
    common = {"abstol": 1e-12, "reltol": 1e-10, "max_num_steps": 50000, "disable_internal_warnings": True}
    assert IDAS().options(1e-10, 1e-12) == {**common, "suppress_algebraic": True}
    assert CVODES().options(1e-10, 1e-12) == {**common, "linear_multistep_method": "adams",
                                             "nonlinear_solver_iteration": "functional"}
    assert CVODES().options(1e-10, 1e-12, max_num_steps=200)["max_num_steps"] == 200


def test_the_specs_of_a_dae():
    dae = winchocp.get_model("ex1").dae({})
    assert set(IDAS().spec(dae)) == {"t", "x", "z", "p", "ode", "alg"}
    assert set(CVODES().spec(dae)) == {"t", "x", "p", "ode"}


# -- the start of a call ---------------------------------------------------------------------
class _Recorder:
    """A stand-in integrator: fails with ``errors`` in turn, then returns its inputs."""

    def __init__(self, *errors):
        self.errors, self.calls = list(errors), []

    def __call__(self, x0, z0, p):
        self.calls.append((x0, z0, p))
        if self.errors:
            raise RuntimeError(self.errors.pop(0))
        return [x0, z0]


def test_idas_retries_a_failed_consistent_initialisation_with_an_offset():
    f = _Recorder("IDACalcIC failed: the line search did not converge")
    z0 = np.array([[-2.0, 3.0]])
    out = IDAS().call(f, "x0", z0, "p")
    assert len(f.calls) == 2 and f.calls[0][1] is z0
    assert np.array_equal(out[1], [[1.0, 7.0]])  # z0 + 1 + |z0|


def test_idas_does_not_retry_other_failures_and_gives_up_after_one_retry():
    f = _Recorder("IDA_CONV_FAIL")
    with pytest.raises(RuntimeError, match="IDA_CONV_FAIL"):
        IDAS().call(f, 0.0, 1.0, 0.0)
    assert len(f.calls) == 1
    f = _Recorder("IDACalcIC failed", "IDACalcIC failed again")
    with pytest.raises(RuntimeError, match="again"):
        IDAS().call(f, 0.0, 1.0, 0.0)
    assert len(f.calls) == 2


def test_cvodes_gives_its_empty_algebraic_input_zero_and_does_not_retry():
    f = _Recorder()
    assert CVODES().call(f, 1.0, None, 2.0) == [1.0, 0.0]
    f = _Recorder("IDACalcIC")
    with pytest.raises(RuntimeError):
        CVODES().call(f, 1.0, None, 2.0)
    assert len(f.calls) == 1


def test_a_method_object_runs_the_simulation_and_the_trajectory_names_it():
    by_name = winchocp.simulate("ex1", method="CVODES", t_end=2.0)
    by_object = winchocp.simulate("ex1", method=CVODES(), t_end=2.0)
    assert by_object.method == by_name.method == "cvodes"
    assert np.array_equal(by_object.x, by_name.x)
    many = winchocp.simulate_many("ex1", [{"M": 50.0}, {"M": 60.0}], method=IDAS(), t_end=1.0)
    assert [tr.method for tr in many] == ["idas", "idas"]
    with pytest.raises(ParameterError, match="method"):
        winchocp.simulate_many("ex1", [{}], method="rk45")


# -- the integrator factory ------------------------------------------------------------------
def _decay():
    t, x, k = ca.SX.sym("t"), ca.SX.sym("x"), ca.SX.sym("k")
    return {"t": t, "x": x, "p": k, "ode": -k * x}


def test_the_factory_integrates_on_the_grid_it_is_given():
    """x' = -k x from x(0) = 1: x(t) = exp(-k t) on the output grid."""
    for grid, times in ((4, [0.25, 0.5, 0.75, 1.0]), ([0.0, 0.3, 1.0], [0.0, 0.3, 1.0])):
        for method in ("cvodes", IDAS()):
            spec = _decay()
            if get_method(method).algebraic:  # a trivial algebraic state z = x
                z = ca.SX.sym("z")
                spec = {**spec, "z": z, "alg": z - spec["x"]}
            f = integrator("test_decay", method, spec, grid, 1e-12, 1e-14, key=("decay", str(method)))
            out = f(x0=1.0, z0=1.0, p=2.0)
            assert np.allclose(np.array(out["xf"]).ravel(), np.exp(-2.0 * np.array(times)), rtol=1e-9, atol=1e-13)


def test_the_factory_caches_by_key_and_options():
    built = []

    def spec():
        built.append(1)
        return _decay()

    f = integrator("test_cache", "cvodes", spec, 3, 1e-8, 1e-10, key="decay")
    assert integrator("test_cache", CVODES(), spec, 3, 1e-8, 1e-10, key="decay") is f
    assert integrator("test_cache", "CVODES", spec, [1 / 3, 2 / 3, 1.0], 1e-8, 1e-10, key="decay") is not f
    assert len(built) == 2  # the spec is built only for an integrator not yet cached
    assert integrator("test_cache", "cvodes", spec, 3, 1e-8, 1e-10, key="decay", max_num_steps=100) is not f
    assert integrator("test_cache", "cvodes", spec, 3, 1e-9, 1e-10, key="decay") is not f
    assert integrator("test_cache", "cvodes", spec, 4, 1e-8, 1e-10, key="decay") is not f
    assert integrator("test_cache", "cvodes", spec, 3, 1e-8, 1e-10, key="other") is not f
    assert integrator("test_cache", "cvodes", spec, 3, 1e-8, 1e-10, key="decay") is f
    assert f.size2_out("xf") == 3 and f.name() == "test_cache"


def test_an_entry_serves_only_its_owner():
    """A key holding id(owner) must not hand a later object that got the same id() the
    integrator of the first one."""
    first, second = object(), object()
    f = integrator("test_owner", "cvodes", _decay, 2, 1e-8, 1e-10, key=7, owner=first)
    assert integrator("test_owner", "cvodes", _decay, 2, 1e-8, 1e-10, key=7, owner=first) is f
    g = integrator("test_owner", "cvodes", _decay, 2, 1e-8, 1e-10, key=7, owner=second)
    assert g is not f
    assert integrator("test_owner", "cvodes", _decay, 2, 1e-8, 1e-10, key=7, owner=second) is g


def test_clear_caches_empties_the_factory():
    f = integrator("test_clear", "cvodes", _decay, 2, 1e-8, 1e-10)
    assert len(integrator.cache) > 0 and integrator.cache in caching._REGISTRY
    winchocp.clear_caches()
    assert len(integrator.cache) == 0
    assert integrator("test_clear", "cvodes", _decay, 2, 1e-8, 1e-10) is not f


def test_the_simulation_and_the_threshold_kernel_build_through_the_factory():
    winchocp.clear_caches()
    winchocp.simulate("ex1", method="idas", t_end=1.0)
    names = [entry[1].name() for entry in integrator.cache.values()]
    assert names == ["ex1_idas_400"]  # n_points = 400; no event, no location step
    winchocp.simulate("ex1", method="idas")  # fully wound: located by one-interval steps
    assert "ex1_idas_1" in [entry[1].name() for entry in integrator.cache.values()]
    winchocp.simulate_many("ex1", [{"M": 50.0 + k} for k in range(10)], method="idas")  # stacked
    names = {entry[1].name() for entry in integrator.cache.values()}
    assert {"ex1_cvodes_stack16_100", "ex1_idas_stack16_400", "ex1_idas_stack16_1"} <= names
    winchocp.threshold("ex3", verify=False)
    assert any(entry[1].name().startswith("thr_ex3_") for entry in integrator.cache.values())


# -- messages on both routes -----------------------------------------------------------------
def test_messages_on_both_routes_go_into_the_error():
    with pytest.raises(RuntimeError) as info:
        with captured_stderr():
            print("through sys.stderr", file=sys.stderr)
            os.write(2, b"through fd 2\n")
            raise RuntimeError("failed")
    assert str(info.value) == "failed SUNDIALS: through sys.stderr through fd 2"


def test_messages_of_a_call_that_succeeds_are_dropped_or_replayed(capfd):
    with captured_stderr():
        print("dropped", file=sys.stderr)
        os.write(2, b"dropped too\n")
    assert capfd.readouterr().err == ""
    with captured_stderr(drop=("overconstrained",), replay=True, stdout=True):
        print("NLP is overconstrained: 3 > 2", file=sys.stderr)
        print("kept", file=sys.stderr)
        print("from stdout")
        os.write(2, b"from fd 2\n\n")
    captured = capfd.readouterr()
    assert captured.err.split("\n") == ["kept", "from stdout", "from fd 2", ""] and captured.out == ""


def test_casadis_overconstrained_warning_is_dropped():
    """CasADi warns through its Python print hook (sys.stderr), not through fd 2."""
    x = ca.SX.sym("x", 2)
    solver = ca.nlpsol("test_square", "ipopt", {"x": x, "f": ca.sumsqr(x), "g": ca.vertcat(x[0] - 1, x[1] - 1, x[0] - x[1])},
                       {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False})
    saved = sys.stderr
    with pytest.raises(RuntimeError) as info:
        with captured_stderr(source="CasADi"):
            solver(x0=[0, 0], lbg=0, ubg=0)
            assert sys.stderr is not saved
            raise RuntimeError("look")
    assert "look CasADi:" in str(info.value) and "NLP is overconstrained" in str(info.value)
    with pytest.raises(RuntimeError) as info:
        with captured_stderr(drop=("NLP is overconstrained",)):
            solver(x0=[0, 0], lbg=0, ubg=0)
            raise RuntimeError("look")
    assert str(info.value) == "look"
    assert sys.stderr is saved


def test_a_nested_capture_keeps_the_messages_of_the_outer_one():
    with pytest.raises(RuntimeError) as info:
        with captured_stderr():
            os.write(2, b"outer\n")
            with captured_stderr():
                os.write(2, b"inner\n")
                print("inner too", file=sys.stderr)
            raise RuntimeError("failed")
    assert str(info.value) == "failed SUNDIALS: outer"


def test_sundials_messages_reach_a_failed_simulation():
    tr = winchocp.simulate("ex1", {"M": 1e30}, method="idas", raise_on_failure=False)
    assert tr.status == "failed" and "SUNDIALS:" in tr.message and not math.isnan(tr.t_final)


def test_a_method_is_a_method():
    assert isinstance(get_method("idas"), Method) and repr(get_method("cvodes")) == "CVODES()"
