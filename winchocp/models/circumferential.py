"""Case 1 (``ex1``): rope wound circumferentially on a drum of constant radius.

Paper eq. (3.1)-(3.6).  Rope: ``ms a = S - ms g``; drum: ``J eps = M - r S`` with
``J = (Mb/2 + mb) r^2`` not differentiated in time, which combines to eq. (3.6)
``(m + Mb/2) r a = M - r ms g``.  Option ``differentiate_inertia`` reproduces the mistake
the paper warns against, ``J eps + (dJ/dt) omega`` with ``dJ/dt = (m/l) v r^2``.  Option
``wound_gravity`` adds the gravity torque of the partly wound outer turn, whose centre of
mass is off the axis: an arc of angle ``theta = x/r + phi_w`` at radius ``r`` from the point
where the rope leaves the drum, potential ``rho g r^2 (1 - cos theta)``, torque
``rho g r^2 sin theta`` against the winding.  See ``docs/model.md``, "Case 1".
"""
from __future__ import annotations

import math

import casadi as ca

from .model import Model, Physics, hanging_rope
from .parameters import Option, Parameter, common_parameters


class Circumferential(Model):
    name = "ex1"
    aliases = ("circumferential",)
    title = "circumferential winding, constant radius"
    equations = "(3.1)-(3.6)"
    parameters = tuple(common_parameters(M=49.25, l=20, m=20, Mb=10, r=0.25, g=9.81,
                                         x0=0, v0=0).values()) + (
        Parameter("phi_w", "rad", 0.0, "angle at which the winding starts (option wound_gravity): "
                  "the rope's end at x = 0, from where the rope leaves the drum", low=0.0, low_open=False,
                  high=2 * math.pi),
    )
    options = (
        Option("differentiate_inertia", (False, True), False,
               "true: differentiate J(x(t)) in time (the mistaken equation of Fig. 3)",
               paper=False, validated=False,
               why="the arriving mass changes J without changing its geometry: no J' omega"),
        Option("wound_gravity", (False, True), False,
               "true: the gravity torque rho g r^2 sin(x/r + phi_w) of the partly wound outer turn",
               paper=False, validated=True,
               why="the ring on the axis is the paper's idealisation; the outer turn's centre of "
                   "mass is off the axis"),
    )
    t_end = 20.0
    ocp_T = 8.0  #: s (the minimum hoisting time at Mmax = 80 N m is 3.33 s)
    holding_torque_hint = "m g r"

    def physics(self, s, options):
        p = s.p
        rho, ms, mb = hanging_rope(s)
        r = p["r"]
        J = (p["Mb"] / 2 + mb) * r**2
        omega, eps = s.v / r, s.a / r
        drum = J * eps - (p["M"] - r * s.S)
        if options["differentiate_inertia"]:
            drum += rho * s.v * r**2 * omega
        kinetic = 0.5 * (p["Mb"] / 2) * r**2 * omega**2 + 0.5 * p["m"] * s.v**2
        potential = -0.5 * rho * p["g"] * (p["l"] - s.x) ** 2
        extra = {}
        if options["wound_gravity"]:
            # the outer turn: the arc from the departure point back to angle theta, its weight
            # rho g r theta at the horizontal offset r sin(theta)/theta from the axis
            theta = s.x / r + p["phi_w"]
            drum += rho * p["g"] * r**2 * ca.sin(theta)
            potential += rho * p["g"] * r**2 * (1 - ca.cos(theta))
            extra["wound_torque"] = rho * p["g"] * r**2 * ca.sin(theta)
        return Physics(ms=ms, mb=mb, r=r, omega=omega, drum=drum,
                       kinetic=kinetic, potential=potential, extra=extra)
