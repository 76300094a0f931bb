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

from .fastcall import buffered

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
_CACHE: dict[int, "Vectorized"] = {}
_REPLAY_FROM = 16  # columns: below this CasADi's own call is cheaper than the replay


class Vectorized:
    """``Vectorized(f)(*args)``: f on every column; each argument is (rows, N) or a scalar."""

    def __init__(self, f: ca.Function):
        self.f = f
        self.program = []
        self.supported = f.is_a("SXFunction") and all(f.sparsity_in(i).is_dense() for i in range(f.n_in()))
        for k in range(f.n_instructions() if self.supported else 0):
            op = f.instruction_id(k)
            if op not in _UNARY and op not in _BINARY and op not in (ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT):
                self.supported = False
                break
            const = f.instruction_constant(k) if op == ca.OP_CONST else None
            self.program.append((op, f.instruction_input(k), f.instruction_output(k), const))
        self.n_out = f.nnz_out(0) if f.n_out() == 1 else None
        self.supported &= self.n_out is not None

    def __call__(self, *args) -> np.ndarray:
        inputs = [_rows(a) for a in args]
        cols = max(a.shape[1] for a in inputs)
        if cols == 0 or any(a.size == 0 for a in inputs):
            return np.zeros((self.f.nnz_out(0), 0))
        if not self.supported or cols < _REPLAY_FROM:
            return self._by_column(inputs, cols)
        work: dict[int, np.ndarray] = {}
        out = np.zeros((self.n_out, cols))
        with np.errstate(all="ignore"):
            for op, arg, res, const in self.program:
                if op == ca.OP_INPUT:
                    src = inputs[arg[0]]
                    work[res[0]] = src[arg[1] if src.shape[0] > 1 else 0]
                elif op == ca.OP_OUTPUT:
                    out[res[1]] = work[arg[0]]
                elif op == ca.OP_CONST:
                    work[res[0]] = const
                elif op in _BINARY:
                    work[res[0]] = _BINARY[op](work[arg[0]], work[arg[1]])
                else:
                    work[res[0]] = _UNARY[op](work[arg[0]])
        return out


    def _by_column(self, args, cols: int) -> np.ndarray:
        """Column by column through CasADi's buffer API (cheaper than a replay on few columns)."""
        call = buffered(self.f)
        wide = [a.shape[1] > 1 for a in args]  # the others are one column for all
        out = np.empty((self.f.nnz_out(0), cols))
        for k in range(cols):
            out[:, k] = call(*(a[:, k:k + 1] if w else a for a, w in zip(args, wide)))[0].ravel()
        return out


def _rows(a) -> np.ndarray:
    """An argument as a 2-D float array (a scalar or a vector is one column)."""
    a = np.asarray(a, dtype=float)
    return a if a.ndim == 2 else a.reshape(-1, 1)


def evaluate(f: ca.Function, *args) -> np.ndarray:
    """``f`` (one dense output) on every column of the arguments, as a (nnz_out, N) array."""
    key = id(f)
    if key not in _CACHE or _CACHE[key].f is not f:
        _CACHE[key] = Vectorized(f)
    return _CACHE[key](*args)
