"""Declarations of a model's inputs: :class:`Parameter` (a number with unit, paper default
and valid range) and :class:`Option` (a discrete modelling choice), and the parameters the
cases share (:func:`common_parameters`; their symbols are those of ``docs/model.md``,
"Notation")."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..checks import as_float, shown
from ..errors import ParameterError

SPEED_OF_LIGHT = 299_792_458.0  #: m/s, the bound on any speed given to the models


@dataclass(frozen=True)
class Parameter:
    """A named model parameter with unit, paper default and valid range.

    ``role`` is ``"physical"`` for an entry of the DAE parameter vector (the torque ``M``
    included) and ``"initial"`` for an initial state (``x0``, ``v0``).  The range is the
    interval ``low .. high``, open at an end where ``*_open`` is true.
    """

    name: str
    unit: str
    default: float
    description: str
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = True
    high_open: bool = True
    role: str = "physical"

    @property
    def allowed(self) -> str:
        if self.low == -math.inf and self.high == math.inf:
            return f"any finite number ({self.unit})"
        if self.low == 0 and self.high == math.inf:
            return f"a finite number {'>' if self.low_open else '>='} 0 ({self.unit})"
        lo = "(" if self.low_open else "["
        hi = ")" if self.high_open else "]"
        return f"a finite number in {lo}{self.low:g}, {self.high:g}{hi} ({self.unit})"

    def check(self, value: Any) -> float:
        """Return ``value`` as a float, or raise :class:`ParameterError` (a string is not a
        number: ``"5"`` is refused, as ``True`` is)."""
        value, given = as_float(value), value
        if value is None:
            raise ParameterError(self.name, f"{shown(given)} is not a number", self.allowed)
        bad = not math.isfinite(value)
        bad |= value < self.low or (self.low_open and value == self.low)
        bad |= value > self.high or (self.high_open and value == self.high)
        if bad:
            raise ParameterError(self.name, f"{value!r} is out of range", self.allowed)
        return value


@dataclass(frozen=True)
class Option:
    """A discrete modelling choice (one of ``choices``) that changes the equations.

    ``paper`` is the value that gives the paper's printed equations and ``validated`` the
    value that agrees with first principles (energy balance, Lagrange's equations; either
    may be the default, both may be the same value), ``why`` says why in one line
    (``docs/model.md``, "Where the paper's equations break first principles").
    """

    name: str
    choices: tuple
    default: Any
    description: str
    paper: Any = None
    validated: Any = None
    why: str = ""

    @property
    def marks(self) -> str:
        """One line: which value is the paper's, which is validated, and why ("" if neither
        is declared)."""
        if self.paper is None and self.validated is None:
            return ""
        parts = [f"{label} {_fmt_choice(value)}" for label, value in
                 (("paper:", self.paper), ("validated:", self.validated)) if value is not None]
        return "; ".join(parts) + (f" ({self.why})" if self.why else "")

    @property
    def allowed(self) -> str:
        return " or ".join(_fmt_choice(c) for c in self.choices)

    def check(self, value: Any) -> Any:
        if isinstance(value, np.bool_):
            value = bool(value)
        if isinstance(value, str) and all(isinstance(c, bool) for c in self.choices):
            value = {"true": True, "false": False}.get(value.strip().lower(), value)
        for choice in self.choices:
            if value == choice and type(value) is type(choice):
                return choice
            if isinstance(value, str) and isinstance(choice, str) and value.strip().lower() == choice.lower():
                return choice  # names of choices are not case-sensitive (as true/false)
        raise ParameterError(self.name, f"{value!r} is not a valid choice", self.allowed)


def _fmt_choice(c: Any) -> str:
    return str(c).lower() if isinstance(c, bool) else str(c)




def common_parameters(**defaults: float) -> dict[str, Parameter]:
    """The parameters shared by the cases, with case-specific paper defaults."""
    pos = dict(low=0.0, low_open=True)
    table = {
        "M": Parameter("M", "N m", 0.0, "torque applied to the drum (control in an OCP)"),
        "l": Parameter("l", "m", 20.0, "total rope length", **pos),
        "m": Parameter("m", "kg", 20.0, "total rope mass (linear density m/l)", **pos),
        "Mb": Parameter("Mb", "kg", 10.0, "drum mass", **pos),
        "r": Parameter("r", "m", 0.25, "drum radius", **pos),
        "r0": Parameter("r0", "m", 0.25, "drum core radius", **pos),
        "g": Parameter("g", "m/s^2", 9.81, "gravitational acceleration", **pos),
        "x0": Parameter("x0", "m", 0.0, "initial wound length (0 <= x0 <= l)", low=0.0,
                        low_open=False, role="initial"),
        # bounded by the speed of light: the model is Newtonian, and near |v0| ~ 1e150 m/s
        # (v0^2 close to the double range) IDAS does not return
        "v0": Parameter("v0", "m/s", 0.0, "initial winding speed", role="initial",
                        low=-SPEED_OF_LIGHT, high=SPEED_OF_LIGHT),
    }
    out = {}
    for name, value in defaults.items():
        base = table[name]
        out[name] = Parameter(**{**base.__dict__, "default": float(value)})
    return out
