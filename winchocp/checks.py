"""Checks of user arguments shared by the public functions.

Each returns the value in its canonical type (float, int, bool, dict) or raises
:class:`~winchocp.errors.ParameterError` naming the argument and what is allowed.  numpy
scalars count as what they hold; ``bool`` is not a number and a string is neither a number
nor a flag (``float("5")`` and ``bool("false")`` would pass silently).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from .errors import ParameterError

NUMBER_TYPES = (int, float, np.integer, np.floating)


def is_number(value: Any) -> bool:
    """A real number (numpy scalars included), not a bool."""
    return isinstance(value, NUMBER_TYPES) and not isinstance(value, (bool, np.bool_))


def number(name: str, value: Any, low: float = -math.inf, high: float = math.inf, *,
           low_open: bool = False, high_open: bool = False, allowed: str | None = None,
           below: str | None = None) -> float:
    """A finite number in the interval [low, high] (ends excluded with ``*_open``).
    ``below``: why a positive value under ``low`` fails (said instead of "out of range")."""
    if allowed is None:
        lo = "(" if low_open else "["
        hi = ")" if high_open else "]"
        allowed = f"a finite number in {lo}{low:g}, {high:g}{hi}"
    if not is_number(value):
        raise ParameterError(name, f"{value!r} is not a number", allowed)
    x = float(value)
    if below is not None and 0 < x < low:
        raise ParameterError(name, f"{value!r} {below}", allowed)
    if not (math.isfinite(x) and (low < x if low_open else low <= x) and (x < high if high_open else x <= high)):
        raise ParameterError(name, f"{value!r} is out of range", allowed)
    return x


def integer(name: str, value: Any, low: int, high: int | None = None, allowed: str | None = None) -> int:
    """An integer in [low, high] (numpy integers included, bools and floats not)."""
    if allowed is None:
        allowed = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high}]"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ParameterError(name, f"{value!r} is not an integer", allowed)
    if value < low or (high is not None and value > high):
        raise ParameterError(name, f"{value!r} is out of range", allowed)
    return int(value)


def flag(name: str, value: Any) -> bool:
    """True or False (numpy bools included; a string such as "false" is refused)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterError(name, f"{value!r} is not a flag", "True or False")
    return bool(value)


def mapping(name: str, value: Any, example: str = "{'M': 50}") -> dict:
    """A mapping of names to values as a dict (None: empty)."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ParameterError(name, f"{type(value).__name__} {value!r} is not a mapping",
                             f"a mapping of names to values, e.g. {example}")
    return dict(value)
