"""Case 3 (``ex3``): radial winding; the radius grows with the wound rope.

Paper eq. (3.11)-(3.25).  Square rope section of side ``gr``: ``r(x) = sqrt(gr x/pi + r0^2)``
(3.12).  Rope: ``ms a = S - ms g``.  Drum: ``(J/r) a + Mg = M - r S`` with the bending moment
``Mg = ms r'' (l - x)/2`` that keeps the free rope straight (option ``bending``; without it
eq. 3.25).  ``r'' = r_xx v^2 + r_x a`` contains ``a``: the drum equation stays linear in ``a``
and is solved for it.  Option ``inertia`` selects J (the paper is not consistent):

- ``paper``: ``(Mb r^2 + mb (r^2 - r0^2))/2`` as printed in (3.24);
- ``paper-components``: ``Mb r0^2/2 + mb (r^2 - r0^2)/2`` from (3.14) + (3.15);
- ``annulus``: ``Mb r0^2/2 + mb (r^2 + r0^2)/2``, a thick cylinder of rope.

Option ``kinematics``: ``paper`` takes ``eps = a/r`` as the paper does; ``exact`` (the
default) differentiates ``omega = v/r(x)``, ``eps = a/r - v^2 r_x/r^2``, and writes the drum
equation that Lagrange's equation of the whole system gives for the chosen J,
``J eps + (J_x - rho r^2) v^2/(2 r) + Mg = M - r S`` (the middle term vanishes for
``annulus``, whose ``J_x = rho r^2``): without ``Mg`` the work of M is then the change of
``J omega^2/2 + ms v^2/2 - rho g (l - x)^2/2``.  The defaults are the validated values
(``annulus``, ``bending = false``, ``exact``).  See ``docs/model.md``, "Case 3".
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
        Option("bending", (True, False), False,
               "true: include the bending moment Mg = ms r'' (l - x)/2 (eq. 3.24); false: eq. 3.25",
               paper=True, validated=False,
               why="a flexible rope carries no couple; it tilts by atan(r''/(g + a)) instead"),
        Option("inertia", ("paper", "paper-components", "annulus"), "annulus",
               "moment of inertia of drum + wound rope (see docs/model.md)",
               paper="paper", validated="annulus",
               why="complete layers of a square rope fill the annulus from r0 to r exactly"),
        Option("kinematics", ("exact", "paper"), "exact",
               "exact: eps = a/r - v^2 r_x/r^2 and Lagrange's drum equation; paper: eps = a/r",
               paper="paper", validated="exact",
               why="the rope is laid at r(x), so v = r omega at every instant"),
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
        if options["kinematics"] == "paper":
            drum = J * s.a / r + bending - (p["M"] - r * s.S)
        else:
            # the v^2 terms come from rope arriving at r(x)
            eps = s.a / r - s.v**2 * r_x / r**2
            J_x = ca.jacobian(J, s.x)
            drum = J * eps + (J_x - rho * r**2) * s.v**2 / (2 * r) + bending - (p["M"] - r * s.S)
        omega = s.v / r
        return Physics(ms=ms, mb=mb, r=r, omega=omega, drum=drum,
                       kinetic=0.5 * J * omega**2 + 0.5 * ms * s.v**2,
                       potential=-0.5 * rho * p["g"] * (p["l"] - s.x) ** 2,
                       extra={"r_dot": r_x * s.v, "bending_moment": bending})
