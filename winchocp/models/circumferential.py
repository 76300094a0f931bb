"""Case 1 (``ex1``): rope wound circumferentially on a drum of constant radius.

Paper eq. (3.1)-(3.6).  Rope: ``ms a = S - ms g``; drum: ``J eps = M - r S`` with
``J = (Mb/2 + mb) r^2`` not differentiated in time, which combines to eq. (3.6)
``(m + Mb/2) r a = M - r ms g``.  Option ``differentiate_inertia`` reproduces the mistake
the paper warns against, ``J eps + (dJ/dt) omega`` with ``dJ/dt = (m/l) v r^2``.
See ``docs/model.md``, "Case 1".
"""
from __future__ import annotations

from .model import Model, Physics, hanging_rope
from .parameters import Option, common_parameters


class Circumferential(Model):
    name = "ex1"
    aliases = ("circumferential",)
    title = "circumferential winding, constant radius"
    equations = "(3.1)-(3.6)"
    parameters = tuple(common_parameters(M=49.25, l=20, m=20, Mb=10, r=0.25, g=9.81,
                                         x0=0, v0=0).values())
    options = (Option("differentiate_inertia", (False, True), False,
                      "true: differentiate J(x(t)) in time (the mistaken equation of Fig. 3)"),)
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
        return Physics(ms=ms, mb=mb, r=r, omega=omega, drum=drum,
                       kinetic=kinetic, potential=potential)
