"""Evaluate a CasADi SX Function on many columns at once with numpy.

CasADi evaluates an SX Function column by column in its virtual machine: about 2 us per
column for the guard and output functions here, which dominates a batch of simulations
(1,000 runs x 400 output points).  The same instruction list, replayed once with numpy
arrays of all columns, costs a few numpy operations per instruction.  Functions with an
instruction this module does not know are evaluated by CasADi instead.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..caching import BoundedCache
from .buffers import buffered

_UNARY = {
    ca.OP_ASSIGN: lambda a: a, ca.OP_NEG: np.negative, ca.OP_SQ: np.square, ca.OP_SQRT: np.sqrt,
    ca.OP_FABS: np.abs, ca.OP_EXP: np.exp, ca.OP_LOG: np.log, ca.OP_SIN: np.sin, ca.OP_COS: np.cos,
    ca.OP_TAN: np.tan, ca.OP_TANH: np.tanh, ca.OP_SIGN: np.sign, ca.OP_INV: lambda a: 1.0 / a,
    ca.OP_TWICE: lambda a: 2.0 * a, ca.OP_FLOOR: np.floor, ca.OP_CEIL: np.ceil,
    ca.OP_NOT: lambda a: (a == 0).astype(float),
}
_BINARY = {
    ca.OP_ADD: np.add, ca.OP_SUB: np.subtract, ca.OP_MUL: np.multiply, ca.OP_DIV: np.divide,
    ca.OP_POW: np.power, ca.OP_CONSTPOW: np.power, ca.OP_FMIN: np.fmin, ca.OP_FMAX: np.fmax,
    ca.OP_ATAN2: np.arctan2, ca.OP_COPYSIGN: np.copysign,
    ca.OP_LT: lambda a, b: (a < b).astype(float), ca.OP_LE: lambda a, b: (a <= b).astype(float),
    ca.OP_EQ: lambda a, b: (a == b).astype(float), ca.OP_NE: lambda a, b: (a != b).astype(float),
    ca.OP_AND: lambda a, b: ((a != 0) & (b != 0)).astype(float),
    ca.OP_OR: lambda a, b: ((a != 0) | (b != 0)).astype(float),
    ca.OP_IF_ELSE_ZERO: lambda c, a: np.where(c != 0, a, 0.0),
}
_CACHE = BoundedCache("numpy replays", 256)  # id(f) -> Vectorized (which keeps f alive)
_REPLAY_FROM = 16  # columns: below this CasADi's own call is cheaper than the replay
#: columns replayed at a time: the work arrays of a block (~60 of them, 128 KB each) stay in
#: the cache; on all 400,000 columns at once each instruction streams through main memory
#: (guards of case 1 on 401,000 columns: 0.22 s at once, 0.018 s in blocks of 16,384)
_BLOCK = 16384


class Vectorized:
    """``Vectorized(f)(*args)``: f on every column; each argument is (rows, N) or a scalar.

    The instruction list is turned once into the source of a Python function, one numpy call
    per instruction: a replay without an interpreter loop (about 1.5x faster on 400 columns).
    """

    def __init__(self, f: ca.Function):
        self.f = f
        self.supported = f.is_a("SXFunction") and all(f.sparsity_in(i).is_dense() for i in range(f.n_in()))
        self.rows = [f.nnz_in(i) for i in range(f.n_in())]
        #: the inputs that are matrices (neither a row nor a column): (rows, columns), else None
        self.matrices = [(f.size1_in(i), f.size2_in(i)) if min(f.size1_in(i), f.size2_in(i)) > 1 else None
                         for i in range(f.n_in())]
        self.n_out = f.nnz_out(0) if f.n_out() == 1 else None
        self.supported &= self.n_out is not None
        self.replay = self._compile() if self.supported else None
        self.supported = self.replay is not None

    def _compile(self):
        """The replay as a Python function ``replay(inputs, out)``; None if an instruction is
        not known here."""
        f, env, body, name = self.f, {}, [], {}  # name: work register -> its latest variable
        for k in range(f.n_instructions()):
            op, arg, res = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
            if op == ca.OP_INPUT:
                body.append(f"w{k} = inputs[{arg[0]}][{arg[1]}]")
            elif op == ca.OP_OUTPUT:
                body.append(f"out[{res[1]}] = {name[arg[0]]}")
                continue
            elif op == ca.OP_CONST:
                body.append(f"w{k} = {float(f.instruction_constant(k))!r}")
            elif op in _BINARY:
                env[f"b{op}"] = _BINARY[op]
                body.append(f"w{k} = b{op}({name[arg[0]]}, {name[arg[1]]})")
            elif op in _UNARY:
                env[f"u{op}"] = _UNARY[op]
                body.append(f"w{k} = u{op}({name[arg[0]]})")
            else:
                return None
            name[res[0]] = f"w{k}"
        source = "def replay(inputs, out):\n" + "".join(f"    {line}\n" for line in body) + "    return out\n"
        env["inf"], env["nan"] = np.inf, np.nan  # repr() of non-finite constants
        exec(compile(source, f"<replay of {f.name()}>", "exec"), env)
        return env["replay"]

    def __call__(self, *args) -> np.ndarray:
        inputs = [_rows(a) for a in args]
        cols = max(a.shape[1] for a in inputs)
        if cols == 0 or any(a.size == 0 for a in inputs):
            return np.zeros((self.f.nnz_out(0), 0))
        if not self.supported or cols < _REPLAY_FROM:
            return self._by_column(inputs, cols)
        for i, (a, rows) in enumerate(zip(inputs, self.rows)):
            if a.shape[0] == 1 and rows > 1:  # one row given for a vector input: every entry
                inputs[i] = np.broadcast_to(a, (rows, a.shape[1]))
        out = np.zeros((self.n_out, cols))
        with np.errstate(all="ignore"):
            for start in range(0, cols, _BLOCK):  # blocks that stay in the processor's cache
                block = slice(start, start + _BLOCK)
                self.replay([a[:, block] if a.shape[1] > 1 else a for a in inputs], out[:, block])
        return out

    def _by_column(self, args, cols: int) -> np.ndarray:
        """Column by column through CasADi's buffer API (cheaper than a replay on few columns).
        A column of a matrix input holds its entries in CasADi's column-major order, as the
        replay reads them; the output is read back in the same order."""
        call = buffered(self.f)
        out = np.empty((self.f.nnz_out(0), cols))
        if not any(self.matrices):  # vectors only: a column is given as it is
            wide = [a.shape[1] > 1 for a in args]  # the others are one column for all
            for k in range(cols):
                out[:, k] = call(*(a[:, k:k + 1] if w else a for a, w in zip(args, wide)))[0].ravel(order="F")
            return out
        per_column = []
        for a, shape in zip(args, self.matrices):
            if shape is not None and a.shape[0] == shape[0] * shape[1]:
                values = [a[:, k].reshape(shape, order="F") for k in range(a.shape[1])]
            else:
                values = [a[:, k:k + 1] for k in range(a.shape[1])]
            per_column.append(values if len(values) > 1 else values * cols)  # one column for all
        for k in range(cols):
            out[:, k] = call(*(values[k] for values in per_column))[0].ravel(order="F")
        return out


def _rows(a) -> np.ndarray:
    """An argument as a 2-D float array (a scalar or a vector is one column)."""
    a = np.asarray(a, dtype=float)
    return a if a.ndim == 2 else a.reshape(-1, 1)


def evaluate(f: ca.Function, *args) -> np.ndarray:
    """``f`` (one dense output) on every column of the arguments, as a (nnz_out, N) array."""
    replay = _CACHE.get(id(f))
    if replay is None or replay.f is not f:
        replay = _CACHE.put(id(f), Vectorized(f))
    return replay(*args)
