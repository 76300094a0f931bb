"""Case 2 (``ex2``): the rope is picked up from the ground below the drum.

Paper eq. (3.9)-(3.10).  Mode 0 (``ground``, x < l - h): the hanging length is h, so
``ms = m h/l``, and the rope lifted from rest must be accelerated to v, a momentum flux
``rho v^2`` carried by the tension.  Mode 1 (``hanging``, x > l - h): the rope end is off the
ground and the case is case 1 with ``ms = m (l - x)/l``.  The simulator switches mode at
``x = l - h`` in both directions (events ``ground_cleared`` / ``ground_touched``).

Option ``flux``: ``pickup`` (the default, validated) applies ``rho v^2`` only while v > 0;
``paper`` uses ``sgn(v) rho v^2`` (the flux opposes the motion also while paying out, as
eq. 3.10 is printed).  Energy: ``(Mb/2 + mb + ms) v^2/2`` kinetic, the potential of the
hanging rope and of the rope on the ground (at depth h), and the power lost at the ground,
``rho |v|^3 / 2`` (the pick-up loss while winding, the kinetic energy of the rope laid down
while paying out).  See ``docs/model.md``, "Case 2" and "Energy".
"""
from __future__ import annotations

import casadi as ca

from ..errors import ParameterError
from .model import EventSpec, Model, Physics
from .parameters import Option, Parameter, common_parameters


class Ground(Model):
    name = "ex2"
    aliases = ("ground", "pickup")
    title = "rope picked up from the ground"
    equations = "(3.9)-(3.10)"
    parameters = tuple(common_parameters(M=60, l=80, m=80, Mb=10, r=0.25, g=9.81,
                                         x0=0, v0=0).values()) + (
        Parameter("h", "m", 20.0, "height of the drum axis above the ground (0 < h < l)",
                  low=0.0),
    )
    options = (Option("flux", ("paper", "pickup"), "pickup",
                      "paper: flux force sgn(v) rho v^2 as in eq. (3.10); "
                      "pickup: rho v^2 only while winding (v > 0)",
                      paper="paper", validated="pickup",
                      why="a rope carries no compression: the rope laid down is stopped by the "
                          "ground, not by the rope above"),)
    modes = ("ground", "hanging")
    extra_events = (
        EventSpec("ground_cleared", +1, "switch", "x reaches l - h: the rope end leaves the ground",
                  lambda s, ph: s.x - (s.p["l"] - s.p["h"]), to_mode=1),
        EventSpec("ground_touched", -1, "switch", "x falls to l - h: the rope end lands again",
                  lambda s, ph: s.x - (s.p["l"] - s.p["h"]), to_mode=0),
    )
    t_end = 40.0
    ocp_T = 15.0  #: s (the minimum hoisting time at Mmax = 80 N m is 7.70 s)
    holding_torque_hint = "m h g r / l"

    def check_relations(self, values):
        if not values["h"] < values["l"]:
            raise ParameterError("h", f"{values['h']!r} is not below the rope length",
                                 f"0 < h < l = {values['l']:g} m")
        super().check_relations(values)

    def switch_position(self, values):
        return values["l"] - values["h"]

    def mode_guard(self, s, ph):
        return s.x - (s.p["l"] - s.p["h"])

    def physics(self, s, options):
        p = s.p
        rho = p["m"] / p["l"]
        on_ground = s.mode < 0.5
        ms = ca.if_else(on_ground, rho * p["h"], p["m"] - rho * s.x)
        mb = rho * s.x
        r = p["r"]
        J = (p["Mb"] / 2 + mb) * r**2
        omega = s.v / r
        drum = J * s.a / r - (p["M"] - r * s.S)
        # flux force rho v^2 per hanging mass rho h
        if options["flux"] == "paper":
            flux = s.v * ca.fabs(s.v) / p["h"]
        else:
            flux = ca.fmax(s.v, 0) ** 2 / p["h"]
        f = ca.if_else(on_ground, flux, 0)
        # the hanging rope from the axis down to depth h (or to l - x), the rest on the ground
        # at depth h; the wound rope on the axis
        h, g = p["h"], p["g"]
        potential = ca.if_else(on_ground, -rho * g * h * (h / 2 + p["l"] - h - s.x),
                               -0.5 * rho * g * (p["l"] - s.x) ** 2)
        return Physics(ms=ms, mb=mb, r=r, omega=omega, drum=drum, f=f,
                       kinetic=0.5 * (p["Mb"] / 2 + mb + ms) * s.v**2, potential=potential,
                       dissipation=ca.if_else(on_ground, 0.5 * rho * ca.fabs(s.v) ** 3, 0),
                       extra={"mp": ca.if_else(on_ground, rho * (p["l"] - p["h"] - s.x), 0)})
