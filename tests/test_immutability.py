"""Results, models and the registry cannot be changed by accident.

Every array a result holds refuses item assignment and ``flags.writeable = True`` (so does
every array it is a view of); every mapping it holds, nested ones included, refuses item
assignment, ``del``, ``update``, ``pop``, ``popitem``, ``clear`` and ``setdefault``; no list
is left to append to.  The same after ``pickle`` and ``copy.deepcopy``, with equal values.
The results come from real calls: ``simulate``, ``simulate_many`` with two worker processes
(the runs come back packed and are unpacked as views of shared buffers), ``threshold`` and
``optimize``.  Their JSON is compared with a dict written out here from the public fields
(not through the package's own serialisation).  A model's ``parameter_map`` and
``option_map`` and the registry ``MODELS`` refuse writes.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import pickle
from collections.abc import Mapping

import numpy as np
import pytest

from winchocp import simulate, simulate_many, optimize, threshold
from winchocp.models import MODELS, get_model
from winchocp.models import registry
from winchocp.results import (ARRAY_FIELDS, EventRecord, MeshInfo, OptimalResult, ReadOnlyDict, SolverStats,
                              ThresholdResult, Trajectory, Verification)
from winchocp.simulation.parallel import MIN_RUNS_PER_WORKER

MAPPING_WRITES = {
    "item assignment": lambda m: m.__setitem__("new", 1.0),
    "item assignment of a key it has": lambda m: m.__setitem__(next(iter(m), "new"), 1.0),
    "del": lambda m: m.__delitem__(next(iter(m), "new")),
    "update": lambda m: m.update({"new": 1.0}),
    "pop": lambda m: m.pop(next(iter(m), "new")),
    "popitem": lambda m: m.popitem(),
    "clear": lambda m: m.clear(),
    "setdefault": lambda m: m.setdefault("new", 1.0),
}


# -- the results, from real calls ----------------------------------------------------------
@pytest.fixture(scope="module")
def trajectory():
    return simulate("ex1", t_end=2)


@pytest.fixture(scope="module")
def wound():
    """A run that ends at an event (the one above stops at t_end, before any)."""
    tr = simulate("ex1")
    assert tr.events and tr.status == "fully_wound"
    return tr


@pytest.fixture(scope="module")
def batch():
    """Enough runs for two worker processes: they come back through the packed form."""
    sets = [{"M": 50.0 + 0.25 * k} for k in range(2 * MIN_RUNS_PER_WORKER)]
    return simulate_many("ex1", sets, workers=2, t_end=2)


@pytest.fixture(scope="module")
def threshold_result():
    return threshold("ex1")


@pytest.fixture(scope="module")
def optimal():
    return optimize("ex1", "time")


@pytest.fixture(scope="module")
def results(trajectory, wound, batch, threshold_result, optimal):
    return {"simulate": trajectory, "simulate to an event": wound, "simulate_many first": batch[0],
            "simulate_many last": batch[-1], "threshold": threshold_result, "optimize": optimal}


RESULT_NAMES = ("simulate", "simulate to an event", "simulate_many first", "simulate_many last", "threshold",
                "optimize")


def held(value, path="r"):
    """Every (path, value) reachable from a result through fields, mappings and sequences."""
    yield path, value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            if not f.name.startswith("_"):
                yield from held(getattr(value, f.name), f"{path}.{f.name}")
    elif isinstance(value, Mapping):
        for k, v in value.items():
            yield from held(v, f"{path}[{k!r}]")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            yield from held(v, f"{path}[{i}]")


def arrays_of(result):
    return {p: v for p, v in held(result) if isinstance(v, np.ndarray)}


def mappings_of(result):
    return {p: v for p, v in held(result) if isinstance(v, Mapping)}


#: mappings each result must hold (so that the checks below are not vacuous)
EXPECTED_MAPPINGS = {
    Trajectory: {"r.params", "r.options", "r.extra"},
    ThresholdResult: {"r.params", "r.options", "r.sensitivities", "r.touching", "r.verified",
                      "r.touching_sensitivities"},
    OptimalResult: {"r.params", "r.options", "r.tolerances", "r.history[0]", "r.history[-1]['verification']"},
}
EXPECTED_ARRAYS = {
    Trajectory: {f"r.{k}" for k in ARRAY_FIELDS} | {"r.extra['work']", "r.extra['power']"},
    ThresholdResult: {"r.history"},
    OptimalResult: {f"r.{k}" for k in ("t", "x", "v", "S", "M", "omega", "r", "taut", "mode")},
}


def assert_array_unwritable(path, a):
    before = a.copy()
    with pytest.raises(ValueError):
        a.flags.writeable = True
    with pytest.raises(ValueError):
        a.setflags(write=True)
    with pytest.raises(ValueError):
        a[...] = 0
    if a.size:
        with pytest.raises(ValueError):
            a.flat[0] = 1
        with pytest.raises(ValueError):
            np.copyto(a, 0)
    base = a.base  # nor can anything it is a view of be made writeable
    while isinstance(base, np.ndarray):
        with pytest.raises(ValueError):
            base.flags.writeable = True
        base = base.base
    assert not a.flags.writeable, path
    np.testing.assert_array_equal(a, before, err_msg=path)


def assert_mapping_unwritable(path, m):
    before = dict(m)
    for write in MAPPING_WRITES.values():
        with pytest.raises((TypeError, AttributeError)):
            write(m)
    alias = m
    alias |= {"new": 1.0}  # a new dict bound to the local name; the mapping stays
    assert "new" not in m and dict(m).keys() == before.keys(), path
    assert all(m[k] is before[k] for k in before), path


def assert_frozen(result):
    kind = type(result)
    arrays, mappings = arrays_of(result), mappings_of(result)
    assert EXPECTED_ARRAYS[kind] <= set(arrays), set(arrays)
    last = f"r.history[{len(getattr(result, 'history', ())) - 1}]"  # the last solve, verified
    assert {p.replace("r.history[-1]", last) for p in EXPECTED_MAPPINGS[kind]} <= set(mappings), set(mappings)
    for path, a in arrays.items():
        assert_array_unwritable(path, a)
    for path, m in mappings.items():
        assert_mapping_unwritable(path, m)
    assert not [p for p, v in held(result) if isinstance(v, (list, set, dict, bytearray))]
    for f in dataclasses.fields(result):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(result, f.name, getattr(result, f.name))


def assert_same(a, b):
    """Equal values, field by field, arrays and mappings included."""
    assert type(a) is type(b)
    pa, pb = dict(held(a)), dict(held(b))
    assert pa.keys() == pb.keys()
    for path, va in pa.items():
        vb = pb[path]
        if isinstance(va, np.ndarray):
            assert va.dtype == vb.dtype and va.shape == vb.shape, path
            np.testing.assert_array_equal(va, vb, err_msg=path)
        elif isinstance(va, float) and math.isnan(va):
            assert isinstance(vb, float) and math.isnan(vb), path
        elif not isinstance(va, (Mapping, tuple)) and not dataclasses.is_dataclass(va):
            assert va == vb and type(va) is type(vb), path
    assert a.to_json() == b.to_json()


@pytest.mark.parametrize("name", RESULT_NAMES)
def test_results_are_frozen(results, name):
    assert_frozen(results[name])


@pytest.mark.parametrize("name", RESULT_NAMES)
@pytest.mark.parametrize("how", ["pickle", "deepcopy", "copy"])
def test_results_stay_frozen_when_copied(results, name, how):
    r = results[name]
    other = {"pickle": lambda x: pickle.loads(pickle.dumps(x)), "deepcopy": copy.deepcopy,
             "copy": copy.copy}[how](r)
    assert_frozen(other)
    assert_same(r, other)


def test_every_run_of_a_batch_is_frozen(batch):
    assert len(batch) == 2 * MIN_RUNS_PER_WORKER
    for tr in batch:
        for path, a in arrays_of(tr).items():
            with pytest.raises(ValueError):
                a.flags.writeable = True
        for path, m in mappings_of(tr).items():
            with pytest.raises(TypeError):
                m["M"] = 0.0
    assert [tr.params["M"] for tr in batch] == [50.0 + 0.25 * k for k in range(len(batch))]


def test_a_result_does_not_hold_the_arrays_it_was_given(trajectory):
    x = np.array(trajectory.x)  # writeable, the caller's
    params = dict(trajectory.params)
    tr = dataclasses.replace(trajectory, x=x, params=params)
    x[:] = -1.0
    params["M"] = -1.0
    assert x.flags.writeable
    np.testing.assert_array_equal(tr.x, trajectory.x)
    assert tr.params == trajectory.params and tr.params["M"] == trajectory.params["M"]
    again = dataclasses.replace(tr, status="t_end")
    assert again.x is tr.x and again.params is tr.params  # frozen already: kept, not copied


# -- the JSON, written out by hand -----------------------------------------------------------
def number(v):
    return None if v is None or not math.isfinite(v) else float(v)


def test_trajectory_json_is_its_fields(trajectory):
    tr = trajectory
    expected = {"case": tr.case, "method": tr.method, "params": dict(tr.params), "options": dict(tr.options),
                **{k: np.asarray(getattr(tr, k)).tolist() for k in ARRAY_FIELDS},
                "events": [{"name": e.name, "t": e.t, "x": e.x, "v": e.v, "t_error": None} for e in tr.events],
                "status": tr.status, "message": tr.message, "max_alg_residual": tr.max_alg_residual,
                "energy_balance_error": tr.energy_balance_error,
                "stats": {"integrator_calls": tr.stats.integrator_calls, "steps": tr.stats.steps,
                          "rhs_evals": tr.stats.rhs_evals, "jac_evals": tr.stats.jac_evals,
                          "interpolated_alg_residual": tr.stats.interpolated_alg_residual},
                "rtol": tr.rtol, "atol": tr.atol,
                "extra": {k: np.asarray(v).tolist() for k, v in tr.extra.items()}, "t_final_error": None}
    assert all(np.all(np.isfinite(getattr(tr, k))) for k in ARRAY_FIELDS)
    assert json.loads(tr.to_json()) == expected
    report = {k: expected[k] for k in ("case", "params", "options", "method", "status", "message",
                                       "max_alg_residual", "energy_balance_error", "stats", "events")}
    report["t_final"] = expected["t"][-1]
    report["final"] = {k: expected[k][-1] for k in ("x", "v", "S", "omega", "r")}
    report["t_final_error"] = None
    assert json.loads(tr.to_json(trajectory=False)) == report == tr.report()
    assert json.loads(json.dumps(tr.report())) == report


def test_threshold_json_is_its_fields(threshold_result):
    r = threshold_result
    fields = {"case": r.case, "params": dict(r.params), "options": dict(r.options),
              "threshold": r.threshold, "sensitivities": dict(r.sensitivities), "method": r.method,
              "characterisation": r.characterisation, "iterations": r.iterations,
              "integrations": r.integrations, "touching": {k: number(v) for k, v in r.touching.items()},
              "verified": dict(r.verified), "status": r.status, "message": r.message,
              "static_torque": r.static_torque, "static_max": r.static_max, "residual": r.residual,
              "error_estimate": number(r.error_estimate),
              "touching_sensitivities": dict(r.touching_sensitivities), "history": r.history.tolist(),
              "horizon": number(r.horizon), "elapsed": r.elapsed, "rtol": r.rtol, "atol": r.atol}
    assert json.loads(r.to_json()) == fields
    keys = ("case", "params", "options", "threshold", "sensitivities", "method", "iterations",
            "integrations", "touching", "verified", "status", "message", "characterisation",
            "static_torque", "static_max", "residual", "error_estimate", "elapsed")
    assert list(r.report()) == list(keys)
    assert json.loads(json.dumps(r.report())) == {k: fields[k] for k in keys}


def test_optimal_json_is_its_fields(optimal):
    r = optimal
    expected = {"case": r.case, "objective": r.objective, "status": r.status, "T": r.T,
                "objective_value": r.objective_value, "iterations": r.iterations, "solve_s": r.solve_s,
                "switching_times": list(r.switching_times),
                "mesh": {"intervals": r.mesh.intervals, "degree": r.mesh.degree,
                         "refinements": r.mesh.refinements, "first_intervals": r.mesh.first_intervals},
                "verification": {"x_error": r.verification.x_error, "v_error": r.verification.v_error,
                                 "max_path_violation": r.verification.max_path_violation,
                                 "message": r.verification.message},
                "converged": r.converged, "message": r.message, "mode_switch_times": list(r.mode_switch_times),
                "params": dict(r.params), "options": dict(r.options)}
    assert json.loads(r.to_json()) == expected
    assert list(json.loads(r.to_json())) == list(expected)
    full = dict(expected, **{k: getattr(r, k).tolist() for k in ("t", "x", "v", "S", "M", "omega", "r",
                                                                  "taut", "mode")})
    full["arcs"] = [{"kind": k, "mode": m, "t_start": a, "t_end": b, "intervals": n} for k, m, a, b, n in r.arcs]
    assert json.loads(r.to_json(trajectory=True)) == full


# -- the records inside the results ----------------------------------------------------------
@pytest.mark.parametrize("name", ["EventRecord", "SolverStats", "MeshInfo", "Verification"])
def test_records_are_frozen(wound, optimal, name):
    rec = {"EventRecord": wound.events[0], "SolverStats": wound.stats, "MeshInfo": optimal.mesh,
           "Verification": optimal.verification}[name]
    assert type(rec).__name__ == name and isinstance(rec, (EventRecord, SolverStats, MeshInfo, Verification))
    values = {f.name: getattr(rec, f.name) for f in dataclasses.fields(rec)}
    assert values and all(isinstance(v, (str, int, float, bool, type(None))) for v in values.values())
    for f in dataclasses.fields(rec):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(rec, f.name, values[f.name])
    with pytest.raises(dataclasses.FrozenInstanceError):
        rec.new_field = 1  # a frozen dataclass takes no new attribute either
    for other in (pickle.loads(pickle.dumps(rec)), copy.deepcopy(rec)):
        assert other == rec and type(other) is type(rec)
    assert json.loads(rec.to_json()) == {k: number(v) if isinstance(v, float) else v for k, v in values.items()}


# -- the mapping type itself ------------------------------------------------------------------
def test_read_only_dict_reads_like_a_dict():
    items = {"b": 2.0, "a": {"c": [1, 2]}, "z": np.arange(3.0)}
    m = ReadOnlyDict(items)
    assert list(m) == ["b", "a", "z"] and len(m) == 3 and "a" in m and "q" not in m
    assert m.get("q") is None and m.get("b") == 2.0 and m["a"] == {"c": (1, 2)}
    assert isinstance(m["a"], ReadOnlyDict) and m["a"]["c"] == (1, 2)
    assert repr(ReadOnlyDict(b=2.0, a="x")) == repr({"b": 2.0, "a": "x"})
    assert ReadOnlyDict(b=2.0, a="x") == {"b": 2.0, "a": "x"} == ReadOnlyDict([("a", "x"), ("b", 2.0)])
    assert ReadOnlyDict(a=1) != {"a": 2} and ReadOnlyDict(a=1) != [("a", 1)]
    with pytest.raises(TypeError):
        hash(m)
    plain = m.copy()
    plain["new"] = 1
    assert type(plain) is dict and "new" not in m
    assert (ReadOnlyDict(a=1) | {"b": 2}) == {"a": 1, "b": 2} and type(ReadOnlyDict(a=1) | {}) is dict
    assert ({"a": 0, "b": 2} | ReadOnlyDict(a=1)) == {"a": 1, "b": 2}
    assert_mapping_unwritable("m", m)
    assert_mapping_unwritable("m['a']", m["a"])
    assert_array_unwritable("m['z']", m["z"])
    items["b"] = 5.0
    items["a"]["c"].append(3)
    assert m["b"] == 2.0 and m["a"]["c"] == (1, 2)  # built from a copy
    with pytest.raises(AttributeError):
        m._data = {}
    for other in (pickle.loads(pickle.dumps(m)), copy.deepcopy(m), copy.copy(m)):
        assert type(other) is ReadOnlyDict and type(other["a"]) is ReadOnlyDict
        assert other["b"] == 2.0 and other["a"] == {"c": (1, 2)}
        np.testing.assert_array_equal(other["z"], np.arange(3.0))
        assert_mapping_unwritable("copy", other)
        assert_array_unwritable("copy['z']", other["z"])


def test_a_result_mapping_is_accepted_as_parameters(trajectory):
    again = simulate("ex1", trajectory.params, t_end=2)
    np.testing.assert_array_equal(again.x, trajectory.x)


# -- models and the registry ------------------------------------------------------------------
@pytest.mark.parametrize("case", sorted(MODELS))
def test_model_tables_are_read_only(case):
    model = get_model(case)
    for other in (model, copy.deepcopy(model), pickle.loads(pickle.dumps(copy.deepcopy(model)))):
        for table in (other.parameter_map, other.option_map):
            before = dict(table)
            for write in MAPPING_WRITES.values():
                with pytest.raises((TypeError, AttributeError)):
                    write(table)
            assert dict(table) == before
        assert set(other.parameter_map) == {p.name for p in model.parameters}
        assert set(other.option_map) == {o.name for o in model.options}


def test_the_registry_is_read_only():
    before = dict(MODELS)
    for write in MAPPING_WRITES.values():
        with pytest.raises((TypeError, AttributeError)):
            write(MODELS)
    assert dict(MODELS) == before and {"ex1", "ex2", "ex3", "ex4"} <= set(MODELS)
    public = {n: v for n, v in vars(registry).items() if not n.startswith("_")}
    assert not [n for n, v in public.items() if isinstance(v, (dict, list, set, bytearray))]
