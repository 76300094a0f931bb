"""Independent reference implementation of the four cases (for the tests only).

Written by hand from ``docs/model.md`` (the model's write-up in this repository) with numpy
and scipy; nothing here imports ``winchocp``.  Every case is reduced to an explicit ODE
x' = v,  v' = a(t, x, v)  by solving the drum equation together with the free-rope equation
S = ms (a + g + f)  for ``a`` (both are linear in ``a`` and ``S``).  :func:`integrate`
integrates it with ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-12, atol 1e-14) segment by
segment (torque breaks, mode switches of case 2), with the events of docs/model.md located
by scipy's event machinery on the dense output.

Closed forms (case 1, from rest at x0 = 0): ``a = c + k^2 x`` with
``k^2 = m g / (l (m + Mb/2))``, ``c = (M/r - m g)/(m + Mb/2)``, hence
``x(t) = (c/k^2)(cosh(k t) - 1)`` and the whole rope is wound at
``T = arccosh(1 + l k^2 / c) / k``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

G = 9.81

#: Paper data per case (docs/model.md), the default options, and the package's default t_end.
#: The paper's options (its printed equations; docs/model.md, "Where the paper's equations
#: break first principles") are ``PAPER_OPTIONS``.
DEFAULTS = {
    "ex1": dict(M=49.25, l=20.0, m=20.0, Mb=10.0, r=0.25, g=G, x0=0.0, v0=0.0, phi_w=0.0),
    "ex2": dict(M=60.0, l=80.0, m=80.0, Mb=10.0, r=0.25, h=20.0, g=G, x0=0.0, v0=0.0),
    "ex3": dict(M=50.0, l=20.0, m=20.0, Mb=10.0, r0=0.25, gr=0.02, g=G, x0=0.0, v0=0.0),
    "ex4": dict(M=40.254, l=20.0, m=20.0, Mb=10.0, r0=0.1, alpha=0.1, g=G, x0=0.0, v0=0.0),
}
OPTIONS = {
    "ex1": dict(differentiate_inertia=False, wound_gravity=False),
    "ex2": dict(flux="pickup"),
    "ex3": dict(bending=False, inertia="annulus", kinematics="exact"),
    "ex4": dict(),
}
PAPER_OPTIONS = {
    "ex1": dict(differentiate_inertia=False, wound_gravity=False),
    "ex2": dict(flux="paper"),
    "ex3": dict(bending=True, inertia="paper", kinematics="paper"),
    "ex4": dict(),
}
T_END = {"ex1": 20.0, "ex2": 40.0, "ex3": 20.0, "ex4": 20.0}


class Case:
    """Right-hand side of one case for one parameter/option set (M given per call)."""

    def __init__(self, case: str, params: dict | None = None):
        self.case = case
        p = dict(DEFAULTS[case])
        o = dict(OPTIONS[case])
        for k, val in (params or {}).items():
            if k in o:
                o[k] = val
            elif k in p:
                p[k] = float(val)
            else:
                raise KeyError(k)
        self.p, self.o = p, o
        self.rho = p["m"] / p["l"]

    # -- geometry and masses ------------------------------------------------------------
    def radius(self, t, x):
        p = self.p
        if self.case in ("ex1", "ex2"):
            return p["r"] + 0.0 * x
        if self.case == "ex3":
            return np.sqrt(p["gr"] * x / math.pi + p["r0"] ** 2)
        return p["r0"] + p["alpha"] * t + 0.0 * x

    def ms(self, x, mode=0):
        """Hanging rope mass."""
        p = self.p
        if self.case == "ex2" and mode == 0:
            return self.rho * p["h"] + 0.0 * x
        return p["m"] - self.rho * x

    def mb(self, x):
        return self.rho * x

    def flux(self, v, mode=0):
        """Momentum-flux force per unit hanging mass f (N/kg); case 2 on the ground only."""
        if self.case != "ex2" or mode != 0:
            return 0.0 * v
        h = self.p["h"]
        if self.o["flux"] == "paper":
            return v * np.abs(v) / h  # sgn(v) rho v^2 / (rho h)
        return np.maximum(v, 0.0) ** 2 / h

    def omega(self, t, x, v):
        if self.case == "ex4":
            r, al = self.radius(t, x), self.p["alpha"]
            return (v * r - x * al) / r**2
        return v / self.radius(t, x)

    # -- dynamics ------------------------------------------------------------------------
    def accel(self, t, x, v, M, mode=0):
        """a from drum equation + rope equation S = ms (a + g + f), solved by hand."""
        p, rho, g = self.p, self.rho, self.p["g"]
        ms = self.ms(x, mode)
        f = self.flux(v, mode)
        if self.case == "ex1":
            # (Mb/2 + mb) r a [+ rho r v^2] = M - r S  ->  (m + Mb/2) r a = M - r ms g [- rho r v^2]
            r = p["r"]
            drag = rho * r * v**2 if self.o["differentiate_inertia"] else 0.0
            if self.o["wound_gravity"]:  # the outer turn's weight rho g r theta at offset r sin(theta)/theta
                drag = drag + rho * g * r**2 * np.sin(x / r + p["phi_w"])
            return (M - r * ms * g - drag) / ((p["m"] + p["Mb"] / 2) * r)
        if self.case == "ex2":
            # (Mb/2 + mb) r a = M - r ms (a + g + f)
            r = p["r"]
            return (M - r * ms * (g + f)) / ((p["Mb"] / 2 + self.mb(x) + ms) * r)
        if self.case == "ex3":
            r0, gr, l, Mb = p["r0"], p["gr"], p["l"], p["Mb"]
            r = self.radius(t, x)
            r_x = gr / (2 * math.pi * r)
            r_xx = -gr**2 / (4 * math.pi**2 * r**3)
            J = self.inertia(x)
            # (J/r) a + b ms (l - x)/2 (r_xx v^2 + r_x a) + r ms (a + g) = M
            b = ms * (l - x) / 2 if self.o["bending"] else 0.0 * x
            if self.o["kinematics"] == "paper":
                return (M - r * ms * g - b * r_xx * v**2) / (J / r + b * r_x + r * ms)
            # exact: J (a/r - v^2 r_x/r^2) + (J_x - rho r^2) v^2/(2 r) + b r'' + r ms (a + g) = M,
            # J_x by hand, with d(r^2)/dx = gr/pi
            J_x = {
                "paper": (Mb * gr / math.pi + rho * (r**2 - r0**2) + rho * x * gr / math.pi) / 2,
                "paper-components": (rho * (r**2 - r0**2) + rho * x * gr / math.pi) / 2,
                "annulus": rho * r**2 + 0.0 * x,
            }[self.o["inertia"]]
            c = (J_x - rho * r**2) / (2 * r)  # the v^2 terms of rope arriving at r(x)
            gain = J * r_x / r**2
            return ((M - r * ms * g - b * r_xx * v**2 + gain * v**2 - c * v**2)
                    / (J / r + b * r_x + r * ms))
        # ex4: J eps + dJ omega = M - r S,  eps = (a r - 2 r alpha omega)/r^2  (r'' = 0)
        Mb, al = p["Mb"], p["alpha"]
        r = self.radius(t, x)
        mb = self.mb(x)
        J = (Mb + mb) * r**2
        dJ = 2 * (Mb + mb) * r * al
        om = self.omega(t, x, v)
        # J (a/r - 2 alpha om / r) + dJ om + r ms (a + g) = M
        return (M - r * ms * g + J * 2 * al * om / r - dJ * om) / (J / r + r * ms)

    def tension(self, t, x, v, M, mode=0):
        a = self.accel(t, x, v, M, mode)
        return self.ms(x, mode) * (a + self.p["g"] + self.flux(v, mode))

    def taut(self, t, x, v, M, mode=0):
        return self.accel(t, x, v, M, mode) + self.p["g"] + self.flux(v, mode)

    def rhs(self, M, mode=0):
        def f(t, y):
            return [y[1], self.accel(t, y[0], y[1], M, mode)]
        return f

    # case 1: mechanical energy (drum as a disc, whole rope moving at v; hanging rope's
    # centre of mass (l - x)/2 below the drum axis)
    def energy(self, x, v):
        p = self.p
        kinetic = 0.5 * (p["Mb"] / 2 + p["m"]) * v**2
        potential = -0.5 * self.rho * p["g"] * (p["l"] - x) ** 2
        return kinetic, potential

    def inertia(self, x):
        """Case 3: J of drum + wound rope for the inertia option (kg m^2)."""
        p = self.p
        r, r0, mb = self.radius(0.0, x), p["r0"], self.mb(x)
        return {
            "paper": (p["Mb"] * r**2 + mb * (r**2 - r0**2)) / 2,
            "paper-components": p["Mb"] * r0**2 / 2 + mb * (r**2 - r0**2) / 2,
            "annulus": p["Mb"] * r0**2 / 2 + mb * (r**2 + r0**2) / 2,
        }[self.o["inertia"]]

    def mechanical_energy(self, x, v, mode=0):
        """Kinetic and potential energy (J) of cases 1-3 (docs/model.md, "Energy"): case 1 with
        the outer turn's potential rho g r^2 (1 - cos(x/r + phi_w)) under wound_gravity; case 2
        with the rope on the ground at depth h; case 3 with (J/2) (v/r)^2 for the drum."""
        p, rho, g = self.p, self.rho, self.p["g"]
        if self.case == "ex1":
            kinetic, potential = self.energy(x, v)
            if self.o["wound_gravity"]:
                potential = potential + rho * g * p["r"] ** 2 * (1 - np.cos(x / p["r"] + p["phi_w"]))
            return kinetic, potential
        if self.case == "ex2":
            ms, h = self.ms(x, mode), p["h"]
            kinetic = 0.5 * (p["Mb"] / 2 + self.mb(x) + ms) * v**2
            if mode == 0:
                return kinetic, -rho * g * h * (h / 2 + p["l"] - h - x)
            return kinetic, -0.5 * rho * g * (p["l"] - x) ** 2
        if self.case == "ex3":
            r = self.radius(0.0, x)
            kinetic = 0.5 * self.inertia(x) * (v / r) ** 2 + 0.5 * self.ms(x) * v**2
            return kinetic, -0.5 * rho * g * (p["l"] - x) ** 2
        raise ValueError("no mechanical energy for case 4 (the mechanism does work)")

    def ground_loss_rate(self, v, mode=0):
        """Case 2: the power lost at the ground (W), rho |v|^3 / 2 in the ground phase."""
        return 0.5 * self.rho * np.abs(v) ** 3 if (self.case == "ex2" and mode == 0) else 0.0 * v

    def initial_mode(self):
        if self.case != "ex2":
            return 0
        p = self.p
        gd = p["x0"] - (p["l"] - p["h"])
        if gd != 0:
            return int(gd > 0)
        if p["v0"] != 0:
            return int(p["v0"] > 0)
        return int(self.accel(0.0, p["x0"], 0.0, p["M"], 1) > 0)


@dataclass
class Segment:
    t0: float
    t1: float
    sol: object  # scipy OdeSolution
    mode: int
    M: float


@dataclass
class RefResult:
    case: Case
    segments: list = field(default_factory=list)
    events: list = field(default_factory=list)  # (name, t, x, v)
    status: str = "t_end"
    t_final: float = 0.0

    def _seg_index(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        starts = np.array([s.t0 for s in self.segments])
        return np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.segments) - 1)

    def y(self, t):
        """State (2, N) at times t (dense output of the segment containing each t)."""
        t = np.atleast_1d(np.asarray(t, float))
        out = np.empty((2, t.size))
        idx = self._seg_index(t)
        for k in np.unique(idx):
            sel = idx == k
            out[:, sel] = self.segments[k].sol(t[sel])
        return out

    def x(self, t):
        return self.y(t)[0]

    def v(self, t):
        return self.y(t)[1]

    def mode(self, t):
        return np.array([self.segments[k].mode for k in self._seg_index(t)])

    def torque(self, t):
        return np.array([self.segments[k].M for k in self._seg_index(t)])

    def _pointwise(self, fun, t):
        t = np.atleast_1d(np.asarray(t, float))
        x, v = self.y(t)
        return np.array([fun(ti, xi, vi, Mi, mi) for ti, xi, vi, Mi, mi
                         in zip(t, x, v, self.torque(t), self.mode(t))])

    def S(self, t):
        return self._pointwise(self.case.tension, t)

    def a(self, t):
        return self._pointwise(self.case.accel, t)

    def taut(self, t):
        return self._pointwise(self.case.taut, t)

    def omega(self, t):
        x, v = self.y(t)
        return self.case.omega(np.asarray(t, float), x, v)

    def event(self, name):
        return next((e for e in self.events if e[0] == name), None)

    def names(self):
        return [e[0] for e in self.events]

    def work(self, t_fine):
        """Work of the torque, integral of M omega dt, by the trapezoid rule on ``t_fine``."""
        om = self.omega(t_fine) * self.torque(t_fine)
        return np.concatenate([[0.0], np.cumsum(0.5 * (om[1:] + om[:-1]) * np.diff(t_fine))])


def _event_specs(c: Case, mode: int):
    """(name, guard(t, y), direction, action, to_mode) of docs/model.md for one mode."""
    p = c.p
    l = p["l"]
    specs = [
        ("fully_wound", lambda t, y: y[0] - l, +1, "terminal", None),
        ("rope_unwound", lambda t, y: y[0], -1, "terminal", None),
        ("stalled", lambda t, y: y[1], -1, "continue", None),
    ]
    if c.case == "ex2":
        edge = l - p["h"]
        if mode == 0:
            specs.append(("ground_cleared", lambda t, y: y[0] - edge, +1, "switch", 1))
        else:
            specs.append(("ground_touched", lambda t, y: y[0] - edge, -1, "switch", 0))
    if c.case == "ex4":
        specs.append(("drum_reversed", lambda t, y: c.omega(t, y[0], y[1]), -1, "continue", None))
    return specs


def _slack_spec(c: Case, M: float, mode: int):
    return ("slack", lambda t, y: c.taut(t, y[0], y[1], M, mode), -1, "terminal", None)


def integrate(case: str, params: dict | None = None, t_end: float | None = None,
              torque=None, rtol: float = 1e-12, atol: float = 1e-14,
              method: str = "DOP853") -> RefResult:
    """Integrate a case like ``winchocp.simulate`` would (same events, same stopping rules).

    ``torque=(breaks, values)`` is integrated segment by segment (``values[i]`` on
    ``[breaks[i], breaks[i+1])``, the last value held to ``t_end``).
    """
    c = Case(case, params)
    p = c.p
    if torque is None:
        breaks, values = [0.0], [p["M"]]
    else:
        breaks, values = list(map(float, torque[0][:-1])), list(map(float, torque[1]))
        if t_end is None:
            t_end = float(torque[0][-1])
    t_end = T_END[case] if t_end is None else float(t_end)
    res = RefResult(case=c)
    t, y, mode = 0.0, np.array([p["x0"], p["v0"]], float), c.initial_mode()
    # a run starting on x = 0 that pays out ends at once (rope cannot be lifted)
    if y[0] == 0.0 and (y[1] < 0 or (y[1] == 0 and c.accel(0.0, 0.0, 0.0, values[0], mode) < 0)):
        frozen = y.copy()
        res.segments.append(Segment(0.0, 0.0, lambda tt: np.repeat(frozen[:, None], np.size(tt), 1),
                                    mode, values[0]))
        res.events.append(("rope_unwound", 0.0, y[0], y[1]))
        res.status, res.t_final = "rope_unwound", 0.0
        return res
    seg = 0
    while t < t_end:
        while seg + 1 < len(breaks) and breaks[seg + 1] <= t:
            seg += 1
        M = values[seg]
        t_stop = min(breaks[seg + 1], t_end) if seg + 1 < len(breaks) else t_end
        specs = _event_specs(c, mode) + [_slack_spec(c, M, mode)]
        evs = []
        for name, fun, direction, action, _ in specs:
            fun.direction = direction
            fun.terminal = action != "continue"
            evs.append(fun)
        sol = solve_ivp(c.rhs(M, mode), (t, t_stop), y, method=method, rtol=rtol, atol=atol,
                        dense_output=True, events=evs)
        if sol.status < 0:
            raise RuntimeError(sol.message)
        res.segments.append(Segment(t, float(sol.t[-1]), sol.sol, mode, M))
        fired = []
        for (name, _, _, action, to_mode), te, ye in zip(specs, sol.t_events, sol.y_events):
            for tk, yk in zip(te, ye):
                if tk <= t and action == "continue":  # a continue event at the segment start
                    continue
                fired.append((float(tk), name, action, to_mode, yk))
        fired.sort(key=lambda e: e[0])
        stop = None
        for tk, name, action, to_mode, yk in fired:
            res.events.append((name, tk, float(yk[0]), float(yk[1])))
            if action != "continue":
                stop = (tk, name, action, to_mode, yk)
                break
        # drop "continue" events recorded past a terminal/switch event
        if stop is not None:
            res.events = [e for e in res.events if e[1] <= stop[0]]
        t, y = float(sol.t[-1]), sol.y[:, -1].copy()
        if stop is None:
            continue
        tk, name, action, to_mode, yk = stop
        if action == "terminal":
            res.status, res.t_final = name, tk
            return res
        mode = to_mode
    res.status, res.t_final = "t_end", t
    return res


# -- closed forms ---------------------------------------------------------------------------
def case1_constants(M=49.25, l=20.0, m=20.0, Mb=10.0, r=0.25, g=G):
    k2 = m * g / (l * (m + Mb / 2))
    c = (M / r - m * g) / (m + Mb / 2)
    return c, k2


def case1_x(t, **p):
    """x(t) of case 1 from rest at x0 = 0 (correct equation)."""
    c, k2 = case1_constants(**p)
    return c / k2 * (np.cosh(np.sqrt(k2) * np.asarray(t)) - 1)


def case1_v(t, **p):
    c, k2 = case1_constants(**p)
    k = np.sqrt(k2)
    return c / k * np.sinh(k * np.asarray(t))


def case1_wound_time(**p):
    """Time at which x reaches l (case 1, rest at x0 = 0, M > m g r)."""
    c, k2 = case1_constants(**p)
    l = p.get("l", 20.0)
    return math.acosh(1 + l * k2 / c) / math.sqrt(k2)


def case4_k(m=20.0, l=20.0, Mb=10.0, g=G):
    """Growth rate of perturbations in case 4.

    With the paper's J, the Coriolis terms cancel exactly (J eps + dJ omega = (Mb + mb) r a),
    so case 4 is the linear ODE  (Mb + m) a = M/r(t) - (m - rho x) g.  A perturbation of the
    state obeys d'' = k^2 d with k^2 = rho g/(Mb + m), whatever M: it grows like cosh(k t).
    """
    return math.sqrt(m / l * g / (Mb + m))


# -- helpers for the tests ------------------------------------------------------------------
_CACHE: dict = {}


def cached(case: str, params: dict | None = None, t_end: float | None = None, torque=None) -> RefResult:
    """:func:`integrate`, memoised (the references are shared by several tests)."""
    key = (case, tuple(sorted((params or {}).items())), t_end,
           None if torque is None else (tuple(torque[0]), tuple(torque[1])))
    if key not in _CACHE:
        _CACHE[key] = integrate(case, params, t_end=t_end, torque=torque)
    return _CACHE[key]


def reference_outputs(ref: RefResult, t, x, v, mode, M=None):
    """S, a, taut, omega, r, ms, mb by hand at given states (no integration involved)."""
    c = ref.case
    t, x, v, mode = (np.asarray(q, float) for q in (t, x, v, mode))
    M = ref.torque(t) if M is None else np.broadcast_to(np.asarray(M, float), t.shape)
    mode = mode.astype(int)
    a = np.array([c.accel(*args) for args in zip(t, x, v, M, mode)])
    f = np.array([c.flux(vi, mi) for vi, mi in zip(v, mode)])
    ms = np.array([c.ms(xi, mi) for xi, mi in zip(x, mode)])
    return dict(a=a, S=ms * (a + c.p["g"] + f), taut=a + c.p["g"] + f, omega=c.omega(t, x, v),
                r=c.radius(t, x), ms=ms, mb=c.mb(x))


def tension_sensitivity(ref: RefResult, t, x, v, mode, M=None):
    """|dS/dx|, |dS/dv| at given states (central differences of the hand-written S)."""
    hx, hv = 1e-6, 1e-6
    def S(dx, dv):
        return reference_outputs(ref, t, np.asarray(x) + dx, np.asarray(v) + dv, mode, M)["S"]
    return np.abs(S(hx, 0) - S(-hx, 0)) / (2 * hx), np.abs(S(0, hv) - S(0, -hv)) / (2 * hv)


GUARDS = {
    "fully_wound": lambda c, t, x, v, M, mode: x - c.p["l"],
    "rope_unwound": lambda c, t, x, v, M, mode: x,
    "stalled": lambda c, t, x, v, M, mode: v,
    "ground_cleared": lambda c, t, x, v, M, mode: x - (c.p["l"] - c.p["h"]),
    "ground_touched": lambda c, t, x, v, M, mode: x - (c.p["l"] - c.p["h"]),
    "drum_reversed": lambda c, t, x, v, M, mode: c.omega(t, x, v),
    "slack": lambda c, t, x, v, M, mode: c.taut(t, x, v, M, mode),
}


def event_time_tolerance(ref: RefResult, event, tol_x: float, tol_v: float) -> float:
    """How far an event time may move if the state is off by (tol_x, tol_v) near it.

    A guard error dg = |g_x| tol_x + |g_v| tol_v shifts the root by dg/|dg/dt| (first order;
    the guard rate is taken with central differences on the hand-written guard and rhs).
    The guard is evaluated in the mode just before the event.
    """
    name, te, xe, ve = event
    c = ref.case
    before = max(te - 1e-9, 0.0)
    M, mode = float(ref.torque(before)[0]), int(ref.mode(before)[0])
    g = lambda t, x, v: GUARDS[name](c, t, x, v, M, mode)
    h = 1e-6
    gx = (g(te, xe + h, ve) - g(te, xe - h, ve)) / (2 * h)
    gv = (g(te, xe, ve + h) - g(te, xe, ve - h)) / (2 * h)
    gt = (g(te + h, xe, ve) - g(te - h, xe, ve)) / (2 * h)
    ae = c.accel(te, xe, ve, M, mode)
    rate = gt + gx * ve + gv * ae
    return (abs(gx) * tol_x + abs(gv) * tol_v) / abs(rate)


def state_errors(tr, ref: RefResult):
    """Pointwise |x - x_ref|, |v - v_ref|, |S - S_ref| on the trajectory's grid.

    S_ref is evaluated at the reference state with the trajectory's mode: at a case-2 switch
    the trajectory keeps one point, in the mode before the switch, and S jumps there by the
    momentum flux rho v^2 (both one-sided values are right); likewise at a torque break.
    """
    y = ref.y(tr.t)
    # output points at a torque break belong to the stretch before it: left-limit torque
    M = ref.torque(np.maximum(tr.t - 1e-9, 0.0))
    S_ref = reference_outputs(ref, tr.t, y[0], y[1], tr.mode, M)["S"]
    return np.abs(tr.x - y[0]), np.abs(tr.v - y[1]), np.abs(tr.S - S_ref)


# -- optimal control ------------------------------------------------------------------------
def torque_gain(c: Case, t, x, v, mode=0):
    """da/dM (1/(kg m)): the drum equation is affine in the torque for every case, so the
    acceleration is a(M) = a(0) + M da/dM with da/dM = 1/(effective inertia / r)."""
    a0 = c.accel(t, x, v, 0.0, mode)
    return c.accel(t, x, v, 1.0, mode) - a0


def taut_torque(c: Case, t, x, v, margin=0.0, mode=0):
    """Torque (N m) on the boundary arc S/ms = ``margin`` (N/kg) of the taut-rope constraint.

    The rope equation S = ms (a + g + f) fixes a = margin - g - f there (``margin`` = 0: the
    hanging rope falls freely, S = 0); the drum equation, affine in M, then gives
    M = (a - a(M = 0)) / (da/dM).
    """
    a_boundary = margin - c.p["g"] - c.flux(v, mode)
    return (a_boundary - c.accel(t, x, v, 0.0, mode)) / torque_gain(c, t, x, v, mode)
