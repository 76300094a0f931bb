"""Bang arcs: the torque sits at its bound, ``upper`` (M = +Mb) or ``lower`` (M = -Mb); Mb is
``Mmax``, or the peak unknown of the ``peak`` objective.  The arc has no torque unknowns."""
from __future__ import annotations

import casadi as ca
import numpy as np

from .base import ArcKind, ArcSymbols, ArcTorque


class BangArc(ArcKind):
    """M = ``sign`` Mb on the whole arc (``sign`` +1: ``upper``, -1: ``lower``)."""

    def __init__(self, name: str, sign: float):
        self.name, self.sign = name, float(sign)

    def torque(self, sym: ArcSymbols) -> ArcTorque:
        return ArcTorque(M0=ca.repmat(self.sign * sym.Mb, 1, sym.n),
                         Mc=ca.repmat(self.sign * sym.Mb, 1, sym.n * sym.d))

    def effort(self, sym, torque):
        return sym.D * sym.Mb**2

    def initial_torque(self, ia, n, d, Mb, guess, breaks, tau, sampled):
        return {}, np.full(n * d, self.sign * Mb), np.full(n, self.sign * Mb)

    def node_torques(self, W, w, ia, n, tau, Mb):
        return np.full((n, tau.size), self.sign * Mb)

    def replay_pieces(self, a, Mb, substeps):
        """One span over the arc."""
        return [(a.duration, self.sign * Mb, a.n * substeps)]
