"""The result of a threshold computation: :class:`ThresholdResult`."""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .base import Result, counted, jsonable
from .frozen import ReadOnlyDict


@dataclass(frozen=True, eq=False, repr=False)
class ThresholdResult(Result):
    """The smallest constant torque that winds the whole rope from rest, and its derivatives.

    ``threshold`` M* (N m); ``sensitivities`` maps every physical parameter of the case to
    dM*/dp (N m per unit of p).  ``method`` names the characterisation G(M) = 0 that was
    solved (``static``, ``x-domain``, ``time-domain``; ``characterisation`` spells it out),
    ``iterations`` the Newton steps, ``integrations`` the integrator calls spent on the
    threshold and its sensitivities (verification runs not counted).  ``touching`` is the
    point where the threshold trajectory reaches zero speed: ``t`` (s; None when it is only
    approached as t -> infinity) and ``x`` (m; in the time domain the state x(T) at the
    horizon ``horizon``).  ``verified`` holds the status of the
    simulations at M*(1 - 1e-6) (``below``, must not be ``fully_wound``) and M*(1 + 1e-6)
    (``above``, must be ``fully_wound``).  ``status`` is ``verified``, ``unverified`` (no
    verification requested) or ``verification_failed``.  The mappings are read-only
    (:class:`~winchocp.results.ReadOnlyDict`), ``history`` cannot be written.
    """

    case: str
    params: Mapping[str, float]
    options: Mapping[str, Any]
    threshold: float
    sensitivities: Mapping[str, float]
    method: str
    characterisation: str
    iterations: int
    integrations: int
    touching: Mapping[str, float | None]
    verified: Mapping[str, str | None]
    status: str
    message: str
    static_torque: float  #: ms(x0) g r(x0), the torque that just starts the motion (N m)
    static_max: float  #: max over x in [x0, l] of the gravity torque ms g r (N m), at t = 0
    residual: float  #: ``|G(M*)|`` at the solution (m^2/s^2 for x-domain, m/s otherwise)
    #: estimated absolute error of M* (N m): last Newton step (+ the horizon error in the time domain)
    error_estimate: float
    #: dx*/dp of the touching point (x-domain only; used by continuation)
    touching_sensitivities: Mapping[str, float] = field(default_factory=ReadOnlyDict)
    history: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: Newton iterates of M
    horizon: float | None = None  #: late time T of the time-domain characterisation (s)
    elapsed: float = math.nan  #: wall time of the threshold and sensitivities (s)
    rtol: float = math.nan
    atol: float = math.nan

    @property
    def success(self) -> bool:
        """True when the simulations on both sides of M* confirmed it (``status`` is
        ``verified``)."""
        return self.status == "verified"

    def _headline(self) -> list[str]:
        return [f"M* = {self.threshold:.10g} N m ({self.method})",
                counted(self.iterations, "Newton iteration"), counted(self.integrations, "integration")]

    def report(self) -> dict[str, Any]:
        """The JSON printed by ``winchocp threshold --json`` (the issue's fields first)."""
        keys = ("case", "params", "options", "threshold", "sensitivities", "method",
                "iterations", "integrations", "touching", "verified", "status", "message",
                "characterisation", "static_torque", "static_max", "residual",
                "error_estimate", "elapsed")
        return {k: jsonable(getattr(self, k)) for k in keys}

    def summary(self) -> str:
        """A few human-readable lines."""
        t = self.touching.get("t")
        ts = "t -> inf" if t is None or not math.isfinite(t) else f"t = {t:.6g} s"
        lines = [
            f"case {self.case}: threshold torque M* = {self.threshold:.12g} N m ({self.method})",
            f"  {self.characterisation}",
            f"  touching point: {ts}, x = {self.touching.get('x', math.nan):.6g} m",
            f"  static torque ms(x0) g r = {self.static_torque:.10g} N m, "
            f"max_x ms g r = {self.static_max:.10g} N m",
            f"  Newton iterations {self.iterations}, integrator calls {self.integrations}, "
            f"|G| = {self.residual:.2e}, error estimate {self.error_estimate:.1e} N m",
            "  sensitivities dM*/dp:",
        ]
        lines += [f"    {k:6s} {v: .10g}" for k, v in self.sensitivities.items()]
        lines.append(f"  verification: below -> {self.verified.get('below')}, "
                     f"above -> {self.verified.get('above')}  [{self.status}]")
        if self.message:
            lines.append(f"  {self.message}")
        return "\n".join(lines)
