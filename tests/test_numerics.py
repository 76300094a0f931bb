"""``winchocp.numerics``: the numpy replay of SX functions and the buffered CasADi calls.

The reference is CasADi itself: the same Function called with DM arguments, column by
column.  Operations whose IEEE result is exactly rounded (+, -, *, /, sqrt, comparisons,
min/max, floor, ...) must agree bit for bit.  The C library's transcendental functions
(exp, log, sin, cos, tan, tanh, pow, atan2), which CasADi calls, and numpy's own (SIMD)
implementations of the same functions are each within an ulp or two of the exact value but
not always the same double (numpy's tanh differs from glibc's in 30% of the columns by up to
4e-16 relative on the development machine): those are compared to 1e-15 relative.
"""
from __future__ import annotations

import importlib
import threading
import zlib

import casadi as ca
import numpy as np
import pytest

from winchocp.caching import clear_caches
from winchocp.numerics import Buffered, Vectorized, buffered, evaluate, forget

replay_module = importlib.import_module("winchocp.numerics.replay")
REPLAY_FROM = replay_module._REPLAY_FROM  # fewer columns than this go through CasADi calls
COLUMNS = [1, REPLAY_FROM - 1, REPLAY_FROM, 3 * REPLAY_FROM + 5]
LIBM_RTOL = 1e-15

@pytest.fixture
def rng(request) -> np.random.Generator:
    """Random numbers of a fixed seed per test (the same whatever else runs)."""
    return np.random.default_rng(zlib.crc32(request.node.nodeid.encode()))


def draw(rng: np.random.Generator, kind: str, shape) -> np.ndarray:
    """Random inputs of one kind: the domain an operation is tested on."""
    if kind == "real":
        return rng.uniform(-3.0, 3.0, shape)
    if kind == "positive":
        return rng.uniform(0.1, 3.0, shape)
    if kind == "nonzero":
        return rng.uniform(0.1, 3.0, shape) * rng.choice([-1.0, 1.0], shape)
    if kind == "tan":
        return rng.uniform(-1.4, 1.4, shape)
    if kind == "ints":  # ties, zeros and both signs for comparisons, logic, sign, min/max
        return rng.integers(-2, 3, shape).astype(float)
    if kind == "mixed":  # integers and fractions, both signs (floor, ceil)
        values = rng.uniform(-3.0, 3.0, shape)
        return np.where(rng.random(shape) < 0.3, np.round(values), values)
    raise ValueError(kind)


def by_casadi(f: ca.Function, *args) -> np.ndarray:
    """f's first output on every column, one DM call per column: (nnz_out, N)."""
    arrays = [np.asarray(a, dtype=float) for a in args]
    arrays = [a if a.ndim == 2 else a.reshape(-1, 1) for a in arrays]
    cols = max(a.shape[1] for a in arrays)
    out = np.empty((f.nnz_out(0), cols))
    for k in range(cols):
        column = [a[:, k] if a.shape[1] > 1 else a[:, 0] for a in arrays]
        column = [np.broadcast_to(c, (f.nnz_in(i),)).reshape(f.size_in(i), order="F")
                  for i, c in enumerate(column)]
        value = f.call([ca.DM(c) for c in column])[0]
        out[:, k] = np.array(value.nonzeros())
    return out


def instructions(f: ca.Function) -> set[int]:
    return {f.instruction_id(k) for k in range(f.n_instructions())}


x, y = ca.SX.sym("x"), ca.SX.sym("y")

#: op -> (expression in x, y; domain of x; domain of y; exact).  Every entry of the replay's
#: tables must be here (checked below), so a new table entry comes with its test.
OPERATIONS = {
    # unary
    ca.OP_NEG: (-x, "real", "real", True),
    ca.OP_SQ: (x ** 2, "real", "real", True),
    ca.OP_SQRT: (ca.sqrt(x), "positive", "real", True),
    ca.OP_FABS: (ca.fabs(x), "real", "real", True),
    ca.OP_EXP: (ca.exp(x), "real", "real", False),
    ca.OP_LOG: (ca.log(x), "positive", "real", False),
    ca.OP_SIN: (ca.sin(x), "real", "real", False),
    ca.OP_COS: (ca.cos(x), "real", "real", False),
    ca.OP_TAN: (ca.tan(x), "tan", "real", False),
    ca.OP_TANH: (ca.tanh(x), "real", "real", False),
    ca.OP_SIGN: (ca.sign(x), "ints", "real", True),
    ca.OP_INV: (1 / x, "nonzero", "real", True),
    ca.OP_TWICE: (2 * x, "real", "real", True),
    ca.OP_FLOOR: (ca.floor(x), "mixed", "real", True),
    ca.OP_CEIL: (ca.ceil(x), "mixed", "real", True),
    ca.OP_NOT: (ca.logic_not(x), "ints", "real", True),
    # binary
    ca.OP_ADD: (x + y, "real", "real", True),
    ca.OP_SUB: (x - y, "real", "real", True),
    ca.OP_MUL: (x * y, "real", "real", True),
    ca.OP_DIV: (x / y, "real", "nonzero", True),
    ca.OP_POW: (x ** y, "positive", "real", False),
    ca.OP_CONSTPOW: (x ** 2.5 + x ** -1.5, "positive", "real", False),
    ca.OP_FMIN: (ca.fmin(x, y), "ints", "ints", True),
    ca.OP_FMAX: (ca.fmax(x, y), "ints", "ints", True),
    ca.OP_ATAN2: (ca.atan2(x, y), "real", "real", False),
    ca.OP_COPYSIGN: (ca.copysign(x, y), "real", "ints", True),
    ca.OP_LT: (x < y, "ints", "ints", True),
    ca.OP_LE: (x <= y, "ints", "ints", True),
    ca.OP_EQ: (x == y, "ints", "ints", True),
    ca.OP_NE: (x != y, "ints", "ints", True),
    ca.OP_AND: (ca.logic_and(x, y), "ints", "ints", True),
    ca.OP_OR: (ca.logic_or(x, y), "ints", "ints", True),
    ca.OP_IF_ELSE_ZERO: (ca.if_else(x < y, x * y, x - y), "ints", "ints", True),
}
#: CasADi simplifies an assignment x = y away, so no SX Function has this instruction
NOT_EMITTED = {ca.OP_ASSIGN}
OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


def assert_same(got: np.ndarray, want: np.ndarray, exact: bool):
    assert got.shape == want.shape
    if exact:
        np.testing.assert_array_equal(got, want)
    else:  # the C library's and numpy's transcendental functions (see the module docstring)
        np.testing.assert_allclose(got, want, rtol=LIBM_RTOL, atol=0.0)


def test_every_replayed_operation_has_a_test():
    tables = set(replay_module._UNARY) | set(replay_module._BINARY)
    assert tables - NOT_EMITTED == set(OPERATIONS), sorted(OP_NAMES[op] for op in tables ^ set(OPERATIONS))
    assert replay_module._UNARY[ca.OP_ASSIGN](np.arange(3.0)).tolist() == [0.0, 1.0, 2.0]


@pytest.mark.parametrize("cols", COLUMNS)
@pytest.mark.parametrize("op", sorted(OPERATIONS), ids=lambda op: OP_NAMES[op])
def test_each_operation_matches_casadi(op, cols, rng):
    expr, kx, ky, exact = OPERATIONS[op]
    f = ca.Function(f"f_{OP_NAMES[op]}", [x, y], [expr])
    assert op in instructions(f)
    assert Vectorized(f).supported
    X, Y = draw(rng, kx, (1, cols)), draw(rng, ky, (1, cols))
    assert_same(evaluate(f, X, Y), by_casadi(f, X, Y), exact)


@pytest.mark.parametrize("cols", COLUMNS)
def test_non_finite_constants(cols, rng):
    """inf, -inf and nan constants are written into the replay's source by repr()."""
    f = ca.Function("nonfinite", [x, y], [ca.vertcat(ca.if_else(x > 0, x, -ca.inf), x * ca.inf, y + np.nan,
                                                     ca.if_else(y > 0, np.nan, y))])
    assert Vectorized(f).supported
    X, Y = draw(rng, "ints", (1, cols)), draw(rng, "ints", (1, cols))
    got, want = evaluate(f, X, Y), by_casadi(f, X, Y)
    np.testing.assert_array_equal(got, want)  # nan == nan here
    assert np.isnan(got[2]).all() and np.isinf(got[1][X[0] != 0]).all()


# -- composite functions: register reuse, vector inputs, matrix outputs --------------------
X3, P2, T1 = ca.SX.sym("X", 3), ca.SX.sym("p", 2), ca.SX.sym("t")


def exact_composite() -> ca.Function:
    """Only exactly rounded operations: the replay must be bit-equal."""
    a, b, c = ca.vertsplit(X3)
    s = a * P2[0] + b * b - c / (1 + P2[1] ** 2)
    g = ca.fmin(s, ca.sqrt(ca.fabs(a) + 1)) - ca.if_else(a >= b, ca.floor(c * T1), ca.ceil(b - T1))
    h = ca.copysign(a, b - c) * (a != c) + ca.logic_and(a > 0, b < T1) - ca.logic_or(c <= 0, a == b)
    k = ca.fmax(g, h) * 2 - ca.sign(s) / (3 + ca.fabs(h))
    return ca.Function("exact", [X3, P2, T1], [ca.vertcat(s, g, h, k, -g * h + s * k)])


def libm_composite() -> ca.Function:
    """Transcendental functions of positive terms, no cancellation: 1e-15 relative."""
    a, b, c = ca.vertsplit(X3)
    u = ca.exp(a / 4) * ca.cos(b / 3) ** 2 + ca.log(2 + c * c) * (1 + ca.tanh(P2[0] ** 2))
    w = (1 + a * a) ** (P2[1] / 3) * (2 + ca.sin(T1)) + ca.atan2(1 + b * b, 2 + c * c) + ca.tan(T1 / 3) ** 2
    return ca.Function("libm", [X3, P2, T1], [ca.vertcat(u, w, u * w, ca.sqrt(u + w))])


@pytest.mark.parametrize("cols", COLUMNS)
@pytest.mark.parametrize("build, exact", [(exact_composite, True), (libm_composite, False)])
def test_composites_with_several_inputs(build, exact, cols, rng):
    f = build()
    assert Vectorized(f).supported
    args = (draw(rng, "mixed", (3, cols)), draw(rng, "real", (2, cols)), draw(rng, "mixed", (1, cols)))
    assert_same(evaluate(f, *args), by_casadi(f, *args), exact)


@pytest.mark.parametrize("cols", COLUMNS)
def test_broadcast_of_scalars_vectors_and_single_rows(cols, rng):
    """A scalar or a 1-D vector is one column for all; one row for a vector input is every
    entry of it."""
    f = exact_composite()
    X = draw(rng, "mixed", (3, cols))
    p, t = np.array([0.5, -1.25]), 0.75
    assert_same(evaluate(f, X, p, t), by_casadi(f, X, p, t), True)
    row = draw(rng, "mixed", (1, cols))  # x = (row, row, row) in every column
    assert_same(evaluate(f, row, p, t), by_casadi(f, np.repeat(row, 3, axis=0), p, t), True)
    t_columns = draw(rng, "mixed", (1, cols))  # one column of X and p for every t
    assert_same(evaluate(f, X[:, :1], p, t_columns), by_casadi(f, X[:, :1], p, t_columns), True)


@pytest.mark.parametrize("cols", COLUMNS)
def test_matrix_output_in_column_major_order(cols, rng):
    V4 = ca.SX.sym("V4", 4)
    A = ca.reshape(V4, 2, 2)  # column-major, as CasADi stores a matrix
    f = ca.Function("mat", [V4, T1], [ca.mtimes(A, A.T) * T1 + A])
    args = (draw(rng, "real", (4, cols)), draw(rng, "real", (1, cols)))
    got = evaluate(f, *args)
    assert got.shape == (4, cols)
    assert_same(got, by_casadi(f, *args), True)
    k = cols - 1  # one column by hand, column-major like CasADi's nonzeros
    a = args[0][:, k].reshape(2, 2, order="F")
    want = (a @ a.T) * args[1][0, k] + a
    np.testing.assert_allclose(got[:, k], want.ravel(order="F"), rtol=1e-15)


@pytest.mark.parametrize("cols", COLUMNS)
def test_matrix_input_given_by_its_nonzeros(cols, rng):
    """A 2 x 2 input is given as its 4 entries (column-major) per column, as the replay
    reads them, on either side of the fallback."""
    A = ca.SX.sym("A", 2, 2)
    f = ca.Function("mat_in", [A, T1], [ca.vertcat(A[0, 1] - A[1, 0], ca.det(A) * T1, ca.trace(A))])
    args = (draw(rng, "real", (4, cols)), draw(rng, "real", (1, cols)))
    assert_same(evaluate(f, *args), by_casadi(f, *args), True)


@pytest.mark.parametrize("cols", COLUMNS)
def test_outputs_that_are_inputs_or_constants(cols, rng):
    f = ca.Function("copy", [X3, T1], [ca.vertcat(X3[2], T1, 3.5, X3[0], X3[2])])
    args = (draw(rng, "real", (3, cols)), draw(rng, "real", (1, cols)))
    assert_same(evaluate(f, *args), by_casadi(f, *args), True)


def test_no_columns_give_an_empty_result():
    f = exact_composite()
    assert evaluate(f, np.zeros((3, 0)), np.zeros(2), 1.0).shape == (5, 0)


# -- which path is taken ------------------------------------------------------------------
@pytest.fixture
def casadi_calls(monkeypatch):
    """Counts the buffered CasADi callers the replay module asks for (its column-by-column
    path); the replay itself asks for none."""
    calls = []

    def counting(f):
        calls.append(f)
        return buffered(f)

    monkeypatch.setattr(replay_module, "buffered", counting)
    return calls


@pytest.mark.parametrize("cols", COLUMNS)
def test_few_columns_go_through_casadi_many_through_the_replay(cols, casadi_calls, rng):
    f = exact_composite()
    args = (draw(rng, "mixed", (3, cols)), draw(rng, "real", (2, cols)), draw(rng, "mixed", (1, cols)))
    assert_same(evaluate(f, *args), by_casadi(f, *args), True)
    assert bool(casadi_calls) == (cols < REPLAY_FROM)


@pytest.mark.parametrize("cols", COLUMNS)
@pytest.mark.parametrize("kind", ["unsupported operation", "MX function"])
def test_functions_the_replay_does_not_know_fall_back_to_casadi(kind, cols, casadi_calls, rng):
    """An instruction missing from the tables (asin, sinh, fmod) or an MX Function is
    evaluated by CasADi on every column: bit-equal, since it is the same evaluation."""
    if kind == "MX function":
        Z = ca.MX.sym("Z", 2)
        f = ca.Function("mx", [Z], [ca.vertcat(ca.sin(Z[0]) * Z[1], Z[0] / (1 + Z[1] ** 2))])
    else:
        Z = ca.SX.sym("Z", 2)
        f = ca.Function("unknown", [Z], [ca.vertcat(ca.asin(Z[0] / 4) + ca.sinh(Z[1]), ca.fmod(Z[0], 0.7))])
    assert not Vectorized(f).supported
    Zs = draw(rng, "real", (2, cols))
    np.testing.assert_array_equal(evaluate(f, Zs), by_casadi(f, Zs))
    assert casadi_calls


def test_the_replay_of_a_function_is_built_once(rng):
    f = exact_composite()
    args = (draw(rng, "mixed", (3, 40)), draw(rng, "real", (2, 40)), draw(rng, "mixed", (1, 40)))
    evaluate(f, *args)
    cached = replay_module._CACHE.get(id(f))
    assert cached is not None and cached.f is f
    evaluate(f, *args)
    assert replay_module._CACHE.get(id(f)) is cached
    g = exact_composite()  # an equal but distinct Function has its own replay
    assert_same(evaluate(g, *args), evaluate(f, *args), True)
    assert replay_module._CACHE.get(id(g)).f is g


# -- Buffered -------------------------------------------------------------------------------
M23, V3, R3 = ca.SX.sym("M", 2, 3), ca.SX.sym("v", 3), ca.SX.sym("r", 1, 3)


def mixed_function() -> ca.Function:
    """A matrix, a column and a row input; a dense matrix, a sparse and a scalar output."""
    dense = ca.mtimes(M23, V3) @ R3 + ca.sin(M23)  # 2 x 3
    sparse = ca.diag(V3 * R3.T) + ca.jacobian(ca.vertcat(V3[0] ** 2, V3[2] * R3[1]), V3)[0, :].T @ ca.DM.ones(1, 3)
    return ca.Function("mixed", [M23, V3, R3], [dense, ca.sparsify(sparse), ca.sum1(V3) * ca.sum2(R3)])


def mixed_inputs(rng):
    return rng.normal(size=(2, 3)), rng.normal(size=3), rng.normal(size=3)


def test_buffered_equals_a_dm_call_for_dense_and_sparse_outputs(rng):
    f = mixed_function()
    assert not f.sparsity_out(1).is_dense() and f.sparsity_out(0).is_dense()
    call = Buffered(f)
    for _ in range(5):
        m, v, r = mixed_inputs(rng)  # v and r as 1-D arrays for the column and the row input
        want = f(m, v, r.reshape(1, 3))
        got = call(m, v, r)
        assert len(got) == 3
        for g, w in zip(got, want):
            assert g.shape == w.shape and g.ndim == 2
            np.testing.assert_array_equal(g, np.array(w))  # structural zeros filled in


def test_buffered_accepts_2d_vectors_and_broadcasts_scalars(rng):
    f = mixed_function()
    call = Buffered(f)
    m, v, r = mixed_inputs(rng)
    want = [np.array(w) for w in f(m, v, r.reshape(1, 3))]
    for args in [(m, v.reshape(3, 1), r.reshape(1, 3)), (m, v, r)]:
        for g, w in zip(call(*args), want):
            np.testing.assert_array_equal(g, w)
    for g, w in zip(call(2.0, 0.5, -1.0), f(2.0 * np.ones((2, 3)), 0.5 * np.ones(3), -np.ones((1, 3)))):
        np.testing.assert_array_equal(g, np.array(w))


def test_buffered_results_are_copies(rng):
    f = mixed_function()
    call = Buffered(f)
    m, v, r = mixed_inputs(rng)
    first = call(m, v, r)
    kept = [a.copy() for a in first]
    first[0][...] = 0.0
    second = call(m, v, r)
    for a, b, c in zip(first[1:], second[1:], kept[1:]):
        assert not np.shares_memory(a, b)
        np.testing.assert_array_equal(b, c)
    np.testing.assert_array_equal(second[0], kept[0])
    call(*mixed_inputs(rng))
    np.testing.assert_array_equal(second[0], kept[0])  # not overwritten by a later call


def test_buffered_checks_the_number_of_inputs(rng):
    f = mixed_function()
    call = Buffered(f)
    m, v, r = mixed_inputs(rng)
    with pytest.raises(TypeError, match="takes 3 to 3 inputs, 2 given"):
        call(m, v)
    with pytest.raises(TypeError, match="4 given"):
        call(m, v, r, r)
    with pytest.raises(TypeError, match="0 given"):
        call()
    empty = ca.SX.sym("e", 0, 1)  # trailing inputs without entries may be left out
    g = ca.Function("trailing", [V3, empty], [2 * V3])
    np.testing.assert_array_equal(Buffered(g)(v)[0], 2 * v.reshape(3, 1))
    np.testing.assert_array_equal(Buffered(g)(v, np.zeros((0, 1)))[0], 2 * v.reshape(3, 1))


def test_buffered_refuses_sparse_inputs():
    s = ca.SX.sym("s", ca.Sparsity.diag(3))
    with pytest.raises(ValueError, match="dense inputs"):
        Buffered(ca.Function("sparse_in", [s], [ca.sum1(ca.sum2(s))]))


def test_a_failed_evaluation_raises_runtime_error(capfd):
    z = ca.MX.sym("z")
    f = ca.Function("checked", [z], [2 * z.attachAssert(z > 0, "z must be positive")])
    call = Buffered(f)
    assert call(1.5)[0][0, 0] == 3.0
    with pytest.raises(RuntimeError, match="z must be positive"):
        call(-1.0)
    # a map over threads reports a failed column through the buffer's return code
    mapped = f.map(4, "thread", 2)
    call = Buffered(mapped)
    np.testing.assert_array_equal(call(np.array([1.0, 2.0, 3.0, 4.0]))[0], [[2.0, 4.0, 6.0, 8.0]])
    with pytest.raises(RuntimeError, match=f"Evaluation of {mapped.name()} failed"):
        call(np.array([1.0, -2.0, 3.0, 4.0]))
    capfd.readouterr()  # CasADi's warning of the failed column


def test_buffered_gives_one_caller_per_function_and_thread():
    f = mixed_function()
    mine = buffered(f)
    assert buffered(f) is mine and mine.f is f
    assert buffered(mixed_function()) is not mine  # an equal but distinct Function
    other = {}

    def in_a_thread():
        other["first"], other["again"] = buffered(f), buffered(f)

    worker = threading.Thread(target=in_a_thread)
    worker.start()
    worker.join()
    assert other["first"] is other["again"] and other["first"] is not mine
    for a, b in zip(mine.args + mine.res, other["first"].args + other["first"].res):
        assert not np.shares_memory(a, b)  # each thread's own memory
    forget(f)  # every thread's caller goes
    assert buffered(f) is not mine
    again = buffered(f)
    clear_caches()
    assert buffered(f) is not again


def test_threads_calling_the_same_function_get_their_own_results(rng):
    f = mixed_function()
    inputs = [mixed_inputs(rng) for _ in range(4)]
    wants = [[np.array(w) for w in f(m, v, r.reshape(1, 3))] for m, v, r in inputs]
    errors = []
    barrier = threading.Barrier(len(inputs))

    def work(k):
        barrier.wait()
        call = buffered(f)
        for _ in range(300):
            for g, w in zip(call(*inputs[k]), wants[k]):
                if not np.array_equal(g, w):
                    errors.append(k)
                    return

    threads = [threading.Thread(target=work, args=(k,)) for k in range(len(inputs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
