"""The static characterisation of the threshold torque (:mod:`winchocp.thresholds`).

``G(M) = a(x0, v=0; M)``: M* = M_s balances the gravity torque ms(x0) g r(x0) at the start
(docs/model.md, "Threshold torque"; eq. 3.6, 3.10).  It holds when w(x; M_s) = v^2 stays
positive on (x0, l]; :func:`static_or_crossing` decides that from the x-domain survey at
M_s and otherwise hands the x-domain Newton its start (a
:class:`~winchocp.thresholds.search.Crossing`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from .search import Crossing, SurveyedSolution

if TYPE_CHECKING:
    from .xdomain import XDomainSearch


@dataclass(frozen=True, kw_only=True, eq=False)
class StaticSolution(SurveyedSolution):
    """M* = M_s, touched at the start (t = 0, x = x0)."""

    method: ClassVar[str] = "static"
    touching_t: ClassVar[float | None] = 0.0

    def characterisation(self) -> str:
        return ("G(M) = a(x0, v=0; M) = 0: M* balances the gravity torque ms(x0) g r(x0) at the start; "
                "w = v^2 stays positive on (x0, l] for M > M*")


def static_or_crossing(search: XDomainSearch, Ms: float, dMs: np.ndarray) -> StaticSolution | Crossing:
    """The static threshold M_s (N m, with dM_s/dp ``dMs``) if no torque above M_s makes w
    touch zero on (x0, l], else the crossing torques that seed Newton on the touching point.

    Surveys w at M_s over [x0, l] and, where the survey sees no crossing, the start
    (:func:`dip_at_start`).
    """
    xs, w, wM = search.survey(Ms)
    crossing = Crossing.of(xs, Ms, w, wM)
    if crossing.torque <= Ms * (1 + 1e-9):
        near = dip_at_start(search, Ms, xs[1] - search.x0)
        if near is None:
            search.history.append(Ms)
            return StaticSolution(threshold=Ms, sensitivities=dMs, touching_x=search.x0, residual=0.0,
                                  error=0.0, survey_x=xs, survey_w=w, survey_wM=wM)
        crossing = near
    return crossing


def dip_at_start(search: XDomainSearch, Ms: float, width: float, zooms: int = 4) -> Crossing | None:
    """The crossing torques of a survey close to x0 that sees w dip below zero at M = Ms
    (N m), or None.

    At Ms the start is an equilibrium (a = 0, so w = w' = 0 at x0); if the gravity torque
    still grows there (w'' = df/dx < 0), w turns negative at once and the threshold lies
    above Ms, with a touching point so close to x0 that the survey grid can step over it
    (case 3 just above the critical gr = 2 pi r0^2 / l: the dip is ~0.03 m long at
    gr = 0.01968, where the threshold is 6.6e-7 above Ms).  Surveys of [x0, x0 + width]
    (m), shrunk by the grid size each time, find it.
    """
    K = search.K
    a, b, mode, _, _ = search.parts[0]
    _, fx, _, fp = (np.array(v, dtype=float).ravel() for v in K.fq(search.x0, 0.0, search.p(Ms, mode)))
    # round-off of a flat gravity torque (case 2 with the rope end on the ground: fx ~ -1e-14)
    # is no dip: compare with the change of w'' across the whole rope that M itself makes
    if not fx[0] < -1e-9 * abs(fp[K.iM]) * Ms / (b - a):
        return None
    for _ in range(zooms):
        width = min(width, b - a)
        Y, S = search.integrate("survey", "grid", [0.0], Ms, mode, a, a + width)
        xs = a + width * np.linspace(0, 1, K.n)[1:]
        crossing = Crossing.of(xs, Ms, Y[0], S[1, 0])  # w(x0) = 0 for every M
        if crossing.torque > Ms * (1 + 1e-12):  # (round-off of w near x0 is ~1e-14 Ms)
            return crossing
        width = xs[1] - a
    return None
