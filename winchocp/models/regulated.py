"""Case 4 (``ex4``): a drum whose radius is driven mechanically, ``r(t) = r0 + alpha t``.

Paper eq. (3.26)-(3.33).  ``J = (Mb + mb) r^2`` (3.28)-(3.29) with the wound mass frozen when
differentiating, so ``dJ/dt = 2 (Mb + mb) r alpha`` (the Coriolis term of 3.33).  Rope length
and rotation are linked by ``x = phi r`` (3.31): ``omega = (v r - x alpha)/r^2`` and
``eps = (a r - 2 r alpha omega)/r^2`` (3.32, r'' = 0).  Drum: ``J eps + dJ/dt omega = M - r S``.
The equations depend on t explicitly.  See ``docs/model.md``, "Case 4".
"""
from __future__ import annotations

from .model import EventSpec, Model, Physics, hanging_rope
from .parameters import Parameter, common_parameters


class Regulated(Model):
    name = "ex4"
    aliases = ("regulated",)
    title = "mechanically regulated radius"
    equations = "(3.26)-(3.33)"
    parameters = tuple(common_parameters(M=40.254, l=20, m=20, Mb=10, r0=0.1, g=9.81,
                                         x0=0, v0=0).values()) + (
        Parameter("alpha", "m/s", 0.1, "radial speed of the drum surface, r = r0 + alpha t",
                  low=0.0, low_open=False),
    )
    extra_events = (
        EventSpec("drum_reversed", -1, "continue", "omega crosses 0 downward",
                  lambda s, ph: ph.omega),
    )
    t_end = 20.0
    ocp_T = 5.0  #: s (the minimum hoisting time at Mmax = 80 N m is 2.20 s)
    holding_torque_hint = "ms g r0"

    def physics(self, s, options):
        p = s.p
        rho, ms, mb = hanging_rope(s)
        alpha = p["alpha"]
        r = p["r0"] + alpha * s.t
        J = (p["Mb"] + mb) * r**2
        dJ = 2 * (p["Mb"] + mb) * r * alpha
        omega = (s.v * r - s.x * alpha) / r**2
        eps = (s.a * r - 2 * r * alpha * omega) / r**2
        drum = J * eps + dJ * omega - (p["M"] - r * s.S)
        return Physics(ms=ms, mb=mb, r=r, omega=omega, drum=drum)
