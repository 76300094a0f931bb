"""Named blocks of the NLP's vectors: the unknowns ``w`` and parameters ``p``
(:class:`NamedVector`) and the constraints ``g`` (:class:`ConstraintStack`)."""
from __future__ import annotations

import casadi as ca
import numpy as np


class NamedVector:
    """Named blocks (rows x cols, column-major) of one symbolic column vector."""

    def __init__(self, name: str):
        self.name = name
        self.blocks: dict[str, tuple[int, tuple[int, int]]] = {}
        self.size = 0
        self.sym = None

    def alloc(self, name: str, rows: int, cols: int = 1) -> None:
        self.blocks[name] = (self.size, (rows, cols))
        self.size += rows * cols

    def create(self) -> ca.MX:
        """The symbol of the whole vector (after every :meth:`alloc`)."""
        self.sym = ca.MX.sym(self.name, self.size)
        return self.sym

    def __getitem__(self, name: str) -> ca.MX:
        off, (r, c) = self.blocks[name]
        return ca.reshape(self.sym[off: off + r * c], r, c)

    def slice(self, name: str) -> slice:
        off, (r, c) = self.blocks[name]
        return slice(off, off + r * c)

    def get(self, vec: np.ndarray, name: str) -> np.ndarray:
        """The block ``name`` of a numeric vector, as a rows x cols array."""
        off, (r, c) = self.blocks[name]
        return np.asarray(vec[off: off + r * c]).reshape((r, c), order="F")

    def has(self, name: str) -> bool:
        return name in self.blocks


class ConstraintStack:
    """Named blocks of the constraint vector g, in the order they are added."""

    def __init__(self):
        self.blocks: dict[str, tuple[int, int]] = {}
        self.parts: list = []
        self.size = 0

    def add(self, name: str, expr) -> None:
        n = expr.numel()
        self.blocks[name] = (self.size, n)
        self.parts.append(ca.vec(expr))
        self.size += n

    def slice(self, name: str) -> slice:
        off, n = self.blocks[name]
        return slice(off, off + n)

    def has(self, name: str) -> bool:
        return name in self.blocks

    def stack(self):
        return ca.vertcat(*self.parts)
