"""Error estimates of event times: each run compared with the same run at tolerances 100
times tighter.

Near a threshold the time of an event is ill-conditioned: case 4 at M = 40.254 N m (the
paper's Fig. 14 run, 0.3 % above its threshold) winds at t = 18.84292 s at rtol 1e-10 and at
18.84288 s at rtol 1e-12.  The difference of the two runs estimates the error of the first
(the second is far more accurate, SUNDIALS' global error being about proportional to the
tolerance), and a printed time then keeps only the digits it supports
(:func:`supported_digits`).
"""
from __future__ import annotations

import dataclasses
import math

from ..checks import ATOL_MIN, RTOL_MIN

#: the reference run's tolerances are the run's divided by this (floored at RTOL_MIN, ATOL_MIN)
TIGHTER = 100.0


def tighter(rtol: float, atol: float) -> tuple[float, float]:
    """The tolerances of the reference run."""
    return max(rtol / TIGHTER, RTOL_MIN), max(atol / TIGHTER, ATOL_MIN)


def with_errors(runs: list, references: list) -> list:
    """``runs`` (Trajectories or RunSummaries) with ``t_error`` on every event and
    ``t_final_error``: the differences to the ``references``.  Where a reference's events
    differ in name or number (the run's outcome itself is not settled at its tolerance) every
    error is ``inf``."""
    out = []
    for run, ref in zip(runs, references):
        same = [e.name for e in run.events] == [e.name for e in ref.events] and run.status == ref.status
        events = tuple(dataclasses.replace(e, t_error=abs(e.t - f.t) if same else math.inf)
                       for e, f in zip(run.events, ref.events if same else run.events))
        final = abs(run.t_final - ref.t_final) if same else math.inf
        out.append(dataclasses.replace(run, events=events, t_final_error=final))
    return out


def supported_digits(value: float, error: float | None, digits: int = 7) -> str:
    """``value`` with the decimals that ``error`` supports: the last one shown is off by
    less than half a unit (``error`` None: ``digits`` significant digits; ``inf``: the value
    followed by ``?``)."""
    if error is None or not math.isfinite(value):
        return f"{value:.{digits}g}"
    if not math.isfinite(error):
        return f"{value:.{digits}g}?"
    decimals = 12
    if error > 0:
        decimals = int(math.floor(-math.log10(2.0 * error)))
        if 2.0 * error >= 10.0 ** -decimals:  # exactly half a unit (or rounded so) is not less
            decimals -= 1
    return f"{value:.{min(max(decimals, 0), 12)}f}"
