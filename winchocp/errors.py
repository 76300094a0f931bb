"""Exceptions raised by winchocp.

Bad input raises a subclass of a built-in exception that names the offending argument, so
that callers can catch ``ValueError`` without importing this module.  Numerical failures
carry the partial result they produced.
"""
from __future__ import annotations

import re
from difflib import get_close_matches
from typing import Any, Iterable


class WinchError(Exception):
    """Base class of every winchocp error."""


class ParameterError(WinchError, ValueError):
    """A parameter, option or argument is unknown or outside its allowed range.

    ``name`` is the offending parameter and ``allowed`` says what would be accepted.
    """

    def __init__(self, name: str, message: str, allowed: str = ""):
        self.name = name
        self.message = message
        self.allowed = allowed
        text = f"{name}: {message}"
        if allowed:
            text += f" (allowed: {allowed})"
        super().__init__(text)

    def __reduce__(self):  # picklable, e.g. raised in a worker process
        return type(self), (self.name, self.message, self.allowed)


class InfeasibleError(WinchError, ValueError):
    """The request is well formed but has no solution (e.g. a torque too small to hoist)."""

    def __init__(self, name: str, message: str):
        self.name = name
        self.message = message
        super().__init__(f"{name}: {message}")

    def __reduce__(self):
        return type(self), (self.name, self.message)


class IntegrationError(WinchError, RuntimeError):
    """The integrator failed; ``t`` is where, ``result`` the partial result up to there."""

    def __init__(self, message: str, t: float, result: Any = None):
        self.t = t
        self.result = result
        super().__init__(message)

    def __reduce__(self):
        return type(self), (self.args[0], self.t, self.result)


class ConvergenceError(IntegrationError):
    """An iteration over integrations (the threshold's Newton solves) did not converge; ``t``
    is NaN where the failure has no time."""


def _normal(name: str) -> str:
    """A name in lower case with the leading zeros of its numbers dropped."""
    return re.sub(r"(?<!\d)0+(\d)", r"\1", name.lower())


def unknown_name(kind: str, name: str, known: Iterable[str]) -> ParameterError:
    """Error for an unknown name, suggesting the closest known one."""
    known = sorted(known)
    same = [k for k in known if _normal(k) == _normal(str(name))]  # MB for Mb, fig3 for fig03
    close = same[:1] or get_close_matches(str(name), known, n=1, cutoff=0.5)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    return ParameterError(name, f"unknown {kind}{hint}", ", ".join(known))
