"""Calling CasADi Functions from numpy without the DM round trip.

``f(x, p)`` from Python converts every argument to a DM and every result back: about 30 us
per call, more than the evaluation of a small SX function (~0.3 us) or a share of an
integration that matters when a run makes a few calls.  CasADi's buffer API binds numpy
arrays to the function's memory once; a call is then a copy in, the evaluation, a copy out.
"""
from __future__ import annotations

import threading

import casadi as ca
import numpy as np

from ..caching import BoundedCache

#: (id(f), thread) -> the Buffered caller of f (which keeps f alive: no other Function can
#: take the id() of the key while the entry exists)
_BUFFERS = BoundedCache("buffered callers", 64)


class Buffered:
    """A CasADi Function with dense inputs, called through its buffer API.

    ``Buffered(f)(*inputs)``: each input is an array of the input's shape (or broadcastable
    to it, or a flat vector for a vector input); returns the outputs as dense 2-D numpy arrays
    (copies; structural zeros of a sparse output filled in).  A failed evaluation raises
    RuntimeError, as a normal call does.  One buffer per thread (the buffer is the memory).
    """

    def __init__(self, f: ca.Function):
        sparse = [f.name_in(i) for i in range(f.n_in()) if not f.sparsity_in(i).is_dense()]
        if sparse:
            raise ValueError(f"Buffered needs dense inputs; {f.name()} has sparse {sparse}")
        self.f = f
        self.buffer, self.trigger = f.buffer()
        self.args = [np.zeros((f.size2_in(i), f.size1_in(i))) for i in range(f.n_in())]
        self.res, self.scatter = [], []
        for i in range(f.n_out()):
            sp = f.sparsity_out(i)
            if sp.is_dense():  # C-order (cols, rows) = CasADi's column-major
                self.res.append(np.zeros((sp.size2(), sp.size1())))
                self.scatter.append(None)
            else:  # the nonzeros, scattered into a dense array on the way out
                self.res.append(np.zeros(sp.nnz()))
                rows, cols = sp.get_triplet()
                self.scatter.append((sp.shape, np.array(rows, dtype=int), np.array(cols, dtype=int)))
        #: inputs that must be given: up to the last one with entries (the rest are empty)
        self.required = max((i + 1 for i, a in enumerate(self.args) if a.size), default=0)
        for i, a in enumerate(self.args):
            self.buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self.buffer.set_res(i, memoryview(r))
        # the views a call writes through and reads from (made once: a view costs ~1 us)
        self._in = [(a.T, a.T.shape if a.ndim == 2 and 1 in a.shape else None) for a in self.args]
        self._out = [(r.T, sc) for r, sc in zip(self.res, self.scatter)]

    def __call__(self, *inputs) -> list[np.ndarray]:
        if not self.required <= len(inputs) <= len(self.args):
            raise TypeError(f"{self.f.name()} takes {self.required} to {len(self.args)} inputs, "
                            f"{len(inputs)} given")
        for (view, vector_shape), value in zip(self._in, inputs):
            if vector_shape is not None:
                value = np.asarray(value)
                if value.ndim == 1:  # a vector for a column or row
                    value = value.reshape(vector_shape)
            view[...] = value
        self.trigger()
        if self.buffer.ret():  # a Map over threads reports a failed column here, not by raising
            raise RuntimeError(f"Evaluation of {self.f.name()} failed")
        return [view.copy() if sc is None else _dense(view, *sc) for view, sc in self._out]

    def stats(self) -> dict:
        return self.buffer.stats()


def _dense(nonzeros: np.ndarray, shape: tuple, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    out = np.zeros(shape)
    out[rows, cols] = nonzeros
    return out


def buffered(f: ca.Function) -> Buffered:
    """The cached :class:`Buffered` caller of ``f`` for the current thread."""
    key = (id(f), threading.get_ident())
    caller = _BUFFERS.get(key)
    if caller is None or caller.f is not f:
        caller = _BUFFERS.put(key, Buffered(f))
    return caller


def forget(f: ca.Function) -> None:
    """Drop the callers of ``f`` (every thread's), e.g. when ``f`` leaves a cache."""
    for key, caller in _BUFFERS.items():
        if caller.f is f:
            _BUFFERS.pop(key)

