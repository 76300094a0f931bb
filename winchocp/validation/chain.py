"""Case 2 (``ex2``) from first principles: the rope as a chain of N point masses.

The rope of length ``l`` and mass ``m`` is split into N links of length ``d = l/N`` and mass
``dm = m/N``, each a point mass at the middle of its link (material coordinate
``s_j = (j - 1/2) d`` from the drum end, j = 1 .. N).  The drum of radius ``r`` and mass
``Mb`` (a uniform cylinder, ``Mb r^2/2``) carries the wound links at radius ``r``; the
links in the air hang vertically from the drum to the ground, height ``h``; the links
on the ground lie at rest.  With ``x`` the wound length, link j is

- wound (on the drum, at the height ``h`` of the axis) while ``s_j < x``,
- hanging (at height ``h - (s_j - x)``) while ``x < s_j < x + h``,
- at rest on the ground otherwise.

Every moving link moves with the rope speed ``v = r omega``, so the moving system (drum,
wound and hanging links) has the generalized mass ``mu = Mb/2 + n dm`` (n moving links)
and, with ``h`` a multiple of ``d``, always ``h/d`` hanging links: between events its mass
and the forces on it are constant, and

    mu a = M/r - rho h g            (rho = m/l),

a constant acceleration, integrated exactly.  The events are the link events:

- winding, link j reaches ``s_j = x + h`` (its height reaches 0): it is jerked from rest
  into motion, a perfectly inelastic jerk that conserves the angular momentum ``mu v r``
  of the moving system; the kinetic energy lost is recorded (``pickup_loss``);
- paying out, the lowest moving link reaches the ground: the ground stops it, with no
  impulse on the chain (the rope transmits no compression); it leaves the moving system
  with its kinetic energy ``dm v^2/2`` (``laid_down``).

The time to the next event is the first positive root of the quadratic of the
constant-acceleration motion.  A run stops when the rope end leaves the ground (``x = l -
h``, the switch ``ground_cleared`` of case 2; the hanging phase is out of scope), when the
rope is unwound (``x = 0``, ``rope_unwound``) or at ``t_end``.

The continuum limit is case 2 of ``docs/model.md`` with ``flux = pickup``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..checks import integer, number
from ..errors import ParameterError
from ..models import get_model

#: the default ``t_end`` (s) of case 2
T_END = 40.0


@dataclass(frozen=True)
class ChainRun:
    """A run of the chain: the state just after each event (and at the start and end).

    ``t`` (s), ``x`` (m), ``v`` (m/s) and ``a`` (m/s², valid until the next entry) are
    tuples of the same length; ``kind`` names each entry (``start``, ``pickup``,
    ``landing``, and last ``ground_cleared``, ``rope_unwound`` or ``t_end``).
    Energies (J), from the start to the end: ``work`` of the torque M, ``kinetic`` and
    ``potential`` changes (potential from the heights of all links, the ground at 0),
    ``pickup_loss`` (kinetic energy lost in the jerks) and ``laid_down`` (kinetic energy
    of the links stopped by the ground).
    """

    N: int
    status: str
    t: tuple[float, ...]
    x: tuple[float, ...]
    v: tuple[float, ...]
    a: tuple[float, ...]
    kind: tuple[str, ...]
    work: float
    kinetic: float
    potential: float
    pickup_loss: float
    laid_down: float

    @property
    def t_final(self) -> float:
        return self.t[-1]

    @property
    def energy_balance_error(self) -> float:
        """``work - (kinetic + potential + pickup_loss + laid_down)`` (J): round-off."""
        return self.work - (self.kinetic + self.potential + self.pickup_loss + self.laid_down)

    def position_at(self, t: float) -> float:
        """The wound length x (m) at time ``t`` (s, within the run)."""
        if not self.t[0] <= t <= self.t[-1]:
            raise ParameterError("t", f"{t!r} is outside the run", f"{self.t[0]:g} <= t <= {self.t[-1]:g} s")
        lo, hi = 0, len(self.t) - 1
        while hi - lo > 1:  # bisection for the last entry with t[i] <= t
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if self.t[mid] <= t else (lo, mid)
        i = hi if self.t[hi] <= t else lo
        tau = t - self.t[i]
        return self.x[i] + self.v[i] * tau + 0.5 * self.a[i] * tau * tau

    def time_at(self, x: float) -> float | None:
        """The first time (s) at which the wound length reaches ``x`` (m); None if never."""
        for i in range(len(self.t) - 1):
            span = self.t[i + 1] - self.t[i]
            if x == self.x[i]:
                return self.t[i]
            tau = _first_time(x - self.x[i], self.v[i], self.a[i])
            if tau is not None and tau <= span:
                return self.t[i] + tau
        return self.t[-1] if x == self.x[-1] else None


def _first_time(dx: float, v: float, a: float) -> float | None:
    """The smallest ``tau > 0`` with ``v tau + a tau^2/2 = dx``; None if there is none."""
    if a == 0.0:
        return dx / v if v != 0.0 and dx / v > 0.0 else None
    if v == 0.0:
        return math.sqrt(2.0 * dx / a) if dx / a > 0.0 else None
    disc = v * v + 2.0 * a * dx
    if disc < 0.0:
        return None
    q = -0.5 * (v + math.copysign(math.sqrt(disc), v))  # roots q/A and C/q, A = a/2, C = -dx
    roots = [q / (0.5 * a)] + ([-dx / q] if q != 0.0 else [])
    positive = [tau for tau in roots if tau > 0.0]
    return min(positive) if positive else None


def _potential(p: Mapping[str, float], N: int, x: float) -> float:
    """The potential energy (J) of all links at wound length ``x``: wound ones at the
    height ``h`` of the axis, hanging ones at ``h - (s_j - x)``, the others at 0."""
    d, h = p["l"] / N, p["h"]
    total = 0.0
    for j in range(1, N + 1):
        s = (j - 0.5) * d
        total += h if s < x else max(0.0, h - (s - x))
    return p["g"] * (p["m"] / N) * total


def _links(p: Mapping[str, float], N: int, name: str, value: float) -> int:
    """``value`` (m) as a whole number of links of length l/N, or a ParameterError."""
    k = round(value * N / p["l"])
    if abs(k * p["l"] / N - value) > 1e-9 * p["l"]:
        raise ParameterError(name, f"{value!r} is not a whole number of links",
                             f"a multiple of l/N = {p['l'] / N:g} m")
    return k


def chain_run(params: Mapping[str, Any] | None = None, N: int = 400, t_end: float | None = None) -> ChainRun:
    """Run the chain of ``N`` links (1 .. 10^6) under the constant torque ``M``.

    ``params``: the parameters of case 2 (``winchocp cases ex2``; ``M``, ``l``, ``m``,
    ``Mb``, ``r``, ``g``, ``h``, ``x0``, ``v0``), missing ones take the paper's data; its
    option ``flux`` is accepted and ignored (the chain has no such choice).  ``h`` and
    ``x0`` must be whole numbers of links (multiples of ``l/N``), with ``x0 <= l - h``
    (the ground phase).  ``t_end`` (s, > 0) defaults to 40 s.
    """
    p, _ = get_model("ex2").resolve(params)
    N = integer("N", N, 1, 10**6)
    t_end = T_END if t_end is None else number("t_end", t_end, 0.0, math.inf, low_open=True)
    n0 = _links(p, N, "h", p["h"])
    w = _links(p, N, "x0", p["x0"])  # wound links: those with s_j < x
    if w > N - n0:
        raise ParameterError("x0", f"{p['x0']!r} is beyond the ground phase", f"0 <= x0 <= l - h = {p['l'] - p['h']:g} m")
    d, dm, top = p["l"] / N, p["m"] / N, p["l"] - p["h"]
    force = p["M"] / p["r"] - n0 * dm * p["g"]  # N: the net force on the moving system
    t, x, v = 0.0, p["x0"], p["v0"]
    rows, kinds, loss, laid, status = [], ["start"], 0.0, 0.0, ""
    if x == top and (v > 0 or (v == 0 and force > 0)):
        status = "ground_cleared"
    while not status:
        mu = p["Mb"] / 2 + (n0 + w) * dm
        a = force / mu
        rows.append((t, x, v, a))
        up = top if w == N - n0 else (w + 0.5) * d
        down = 0.0 if w == 0 else (w - 0.5) * d
        candidates = [(_first_time(up - x, v, a), up), (_first_time(down - x, v, a), down)]
        tau, target = min(((tau, xt) for tau, xt in candidates if tau is not None), default=(math.inf, x))
        if t + tau >= t_end:
            tau, status = t_end - t, "t_end"
            target = x + v * tau + 0.5 * a * tau * tau
        t, v, x = t + tau, v + a * tau, target
        if status:
            break
        if target in (top, 0.0):
            status = "ground_cleared" if target == top else "rope_unwound"
        elif target == up:  # the next link is jerked into motion: mu v conserved
            w += 1
            kinds.append("pickup")
            mu_new = mu + dm
            loss += 0.5 * mu * v * v * (1.0 - mu / mu_new)
            v *= mu / mu_new
        else:  # the lowest moving link lands: no impulse on the chain
            w -= 1
            kinds.append("landing")
            laid += 0.5 * dm * v * v
    rows.append((t, x, v, force / (p["Mb"] / 2 + (n0 + w) * dm)))
    return _finish(p, N, status, rows, kinds, loss, laid, n0 + w)


def _finish(p, N, status, rows, kinds, loss, laid, n_moving) -> ChainRun:
    mu0 = p["Mb"] / 2 + (_links(p, N, "h", p["h"]) + _links(p, N, "x0", p["x0"])) * p["m"] / N
    mu1 = p["Mb"] / 2 + n_moving * p["m"] / N
    x1, v1 = rows[-1][1], rows[-1][2]
    kinetic = 0.5 * mu1 * v1 * v1 - 0.5 * mu0 * p["v0"] ** 2
    potential = _potential(p, N, x1) - _potential(p, N, p["x0"])
    t, x, v, a = (tuple(column) for column in zip(*rows))
    return ChainRun(N=N, status=status, t=t, x=x, v=v, a=a, kind=tuple(kinds[:len(rows) - 1]) + (status,),
                    work=p["M"] * (x1 - p["x0"]) / p["r"], kinetic=kinetic, potential=potential,
                    pickup_loss=loss, laid_down=laid)
