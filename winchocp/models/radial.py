"""Case 3 (``ex3``): radial winding; the radius grows with the wound rope.

Paper eq. (3.11)-(3.25).  Square rope section of side ``gr``: ``r(x) = sqrt(gr x/pi + r0^2)``
(3.12).  Rope: ``ms a = S - ms g``.  Drum: ``(J/r) a + Mg = M - r S`` with the bending moment
``Mg = ms r'' (l - x)/2`` that keeps the free rope straight (option ``bending``; without it
eq. 3.25).  ``r'' = r_xx v^2 + r_x a`` contains ``a``: the drum equation stays linear in ``a``
and is solved for it.  Option ``inertia`` selects J (the paper is not consistent):

- ``paper``: ``(Mb r^2 + mb (r^2 - r0^2))/2`` as printed in (3.24);
- ``paper-components``: ``Mb r0^2/2 + mb (r^2 - r0^2)/2`` from (3.14) + (3.15);
- ``annulus``: ``Mb r0^2/2 + mb (r^2 + r0^2)/2``, a thick cylinder of rope.

See ``docs/model.md``, "Case 3".
"""
from __future__ import annotations

import math

import casadi as ca

from .model import Model, Physics, hanging_rope
from .parameters import Option, Parameter, common_parameters


class Radial(Model):
    name = "ex3"
    aliases = ("radial",)
    title = "radial winding, growing radius"
    equations = "(3.11)-(3.25)"
    parameters = tuple(common_parameters(M=50, l=20, m=20, Mb=10, r0=0.25, g=9.81,
                                         x0=0, v0=0).values()) + (
        Parameter("gr", "m", 0.02, "rope thickness (square cross-section)", low=0.0),
    )
    options = (
        Option("bending", (True, False), True,
               "true: include the bending moment Mg = ms r'' (l - x)/2 (eq. 3.24); false: eq. 3.25"),
        Option("inertia", ("paper", "paper-components", "annulus"), "paper",
               "moment of inertia of drum + wound rope (see docs/model.md)"),
    )
    t_end = 20.0
    ocp_T = 6.0  #: s (the minimum hoisting time at Mmax = 80 N m is 3.64 s)
    holding_torque_hint = "ms g r(x0)"

    def physics(self, s, options):
        p = s.p
        rho, ms, mb = hanging_rope(s)
        r0, gr = p["r0"], p["gr"]
        r = ca.sqrt(gr * s.x / math.pi + r0**2)
        r_x = gr / (2 * math.pi * r)
        r_xx = -(gr**2) / (4 * math.pi**2 * r**3)
        r_dd = r_xx * s.v**2 + r_x * s.a
        J = {
            "paper": (p["Mb"] * r**2 + mb * (r**2 - r0**2)) / 2,
            "paper-components": p["Mb"] * r0**2 / 2 + mb * (r**2 - r0**2) / 2,
            "annulus": p["Mb"] * r0**2 / 2 + mb * (r**2 + r0**2) / 2,
        }[options["inertia"]]
        bending = ms * r_dd * (p["l"] - s.x) / 2 if options["bending"] else 0
        drum = J * s.a / r + bending - (p["M"] - r * s.S)
        return Physics(ms=ms, mb=mb, r=r, omega=s.v / r, drum=drum,
                       extra={"r_dot": r_x * s.v, "bending_moment": bending})
