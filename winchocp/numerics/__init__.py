"""Calling CasADi from numpy: buffered calls, a numpy replay of SX functions on many
columns, and SUNDIALS' C-level messages kept off the terminal.

These helpers know nothing of the models; every solver of the package uses them.
"""
from __future__ import annotations

from .buffers import Buffered, buffered, forget
from .replay import Vectorized, evaluate
from .stderr import captured_stderr

__all__ = ["Buffered", "Vectorized", "buffered", "captured_stderr", "evaluate", "forget"]
