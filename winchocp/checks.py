"""Checks of user arguments shared by the public functions.

Each returns the value in its canonical type (float, int, bool, dict) or raises
:class:`~winchocp.errors.ParameterError` naming the argument and what is allowed.  A number
is anything ``float()`` takes except strings and bools (numpy scalars and 0-d arrays,
fractions, decimals, a 1 x 1 CasADi DM); a string is neither a number nor a flag
(``float("5")`` and ``bool("false")`` would pass silently).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from .errors import ParameterError

#: smallest relative tolerance any solver accepts: ~50 unit round-offs (2.2e-16); below it
#: the integrators' error test cannot be passed in double precision (both methods run
#: every case at 1e-14)
RTOL_MIN = 1e-14
#: smallest absolute tolerance any solver accepts (m, m/s): far below any physical use
ATOL_MIN = 1e-30

_NOT_NUMBERS = (str, bytes, bool, np.bool_, np.str_, np.bytes_)


def as_float(value: Any) -> float | None:
    """``value`` as a float if it is a real number (see the module doc), else None."""
    if isinstance(value, _NOT_NUMBERS) or (isinstance(value, np.ndarray) and (value.ndim or value.dtype.kind in "USb")):
        return None
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):  # OverflowError: an int beyond 1e308
        return None


def shown(value: Any) -> str:
    """``repr(value)``, cut to a readable length (10**400 has 401 digits)."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def is_number(value: Any) -> bool:
    """A real number that ``float()`` takes, not a string or a bool."""
    return as_float(value) is not None


def number(name: str, value: Any, low: float = -math.inf, high: float = math.inf, *,
           low_open: bool = False, high_open: bool = False, allowed: str | None = None,
           below: str | None = None) -> float:
    """A finite number in the interval [low, high] (ends excluded with ``*_open``).
    ``below``: why a positive value under ``low`` fails (said instead of "out of range")."""
    if allowed is None:
        lo = "(" if low_open else "["
        hi = ")" if high_open else "]"
        allowed = f"a finite number in {lo}{low:g}, {high:g}{hi}"
    x = as_float(value)
    if x is None:
        raise ParameterError(name, f"{shown(value)} is not a number", allowed)
    if below is not None and 0 < x < low:
        raise ParameterError(name, f"{shown(value)} {below}", allowed)
    if not (math.isfinite(x) and (low < x if low_open else low <= x) and (x < high if high_open else x <= high)):
        raise ParameterError(name, f"{shown(value)} is out of range", allowed)
    return x


def integer(name: str, value: Any, low: int, high: int | None = None, allowed: str | None = None) -> int:
    """An integer in [low, high] (numpy integers included, bools and floats not)."""
    if allowed is None:
        allowed = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high}]"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ParameterError(name, f"{shown(value)} is not an integer", allowed)
    if value < low or (high is not None and value > high):
        raise ParameterError(name, f"{shown(value)} is out of range", allowed)
    return int(value)


def flag(name: str, value: Any) -> bool:
    """True or False (numpy bools and the integers 0 and 1 included; a string such as
    "false", None or a list is refused)."""
    ok = isinstance(value, (bool, np.bool_)) or (isinstance(value, (int, np.integer)) and value in (0, 1))
    if not ok:
        raise ParameterError(name, f"{shown(value)} is not a flag", "True or False")
    return bool(value)


def mapping(name: str, value: Any, example: str = "{'M': 50}") -> dict:
    """A mapping of names to values as a dict (None: empty)."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ParameterError(name, f"{type(value).__name__} {value!r} is not a mapping",
                             f"a mapping of names to values, e.g. {example}")
    return dict(value)
