"""The four cases as explicit ODEs with their events, written by hand from docs/model.md.

Shared by the benchmarks (not a test, not part of the package): ``bench_simulate.py`` and
``bench_batch.py`` integrate them with ``scipy.integrate.solve_ivp`` (:func:`make_problem`,
:func:`scipy_run`), and ``dop853_numba.py`` compiles the same scalar functions with numba.
Nothing here is taken from ``winchocp``.

Each case is ``x' = v, v' = acc(t, x, v, mode, P)``, with the drum equation and the rope
equation ``S = ms (a + g + f)`` solved for ``a`` by hand.  ``P`` is a flat vector of floats
(see :data:`NAMES`, :func:`vector`), so that the functions are plain scalar code that
numba compiles as it is.  Events (docs/model.md, "Events"): the terminal ``fully_wound``
(x - l, upwards), ``rope_unwound`` (x, downwards) and ``slack`` (a + g + f, downwards),
the recorded ``stalled`` (v, downwards) and, in case 4, ``drum_reversed`` (omega,
downwards); case 2 switches between its phases ``ground`` (mode 0) and ``hanging`` (mode 1)
at x = l - h (``ground_cleared`` upwards, ``ground_touched`` downwards).  Only the default
options are written here, and case 2's ``flux`` (``paper`` or ``pickup``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

PI = math.pi
#: the order of the parameter vector P (the last entry: a case's own length / speed; FLUX:
#: 1.0 for case 2's flux=paper, 0.0 for flux=pickup)
NAMES = ("M", "l", "m", "Mb", "radius", "g", "x0", "v0", "extra", "flux")
M, L, MASS, MB, R, G, X0, V0, X, FLUX = range(len(NAMES))
#: the parameter stored at P[R] and P[X] per case
RADIUS = {"ex1": "r", "ex2": "r", "ex3": "r0", "ex4": "r0"}
EXTRA = {"ex1": None, "ex2": "h", "ex3": "gr", "ex4": "alpha"}

#: event indices, names, directions and kinds (0 recorded, 1 terminal, 2 switch of mode)
FULLY_WOUND, ROPE_UNWOUND, STALLED, SLACK, DRUM_REVERSED, GROUND_CLEARED, GROUND_TOUCHED = range(7)
EVENTS = ("fully_wound", "rope_unwound", "stalled", "slack", "drum_reversed", "ground_cleared",
          "ground_touched")
DIRECTION = np.array([1.0, -1.0, -1.0, -1.0, -1.0, 1.0, -1.0])
KIND = np.array([1, 1, 0, 1, 0, 2, 2])
#: the mode a switch event leads to (-1: no switch)
TARGET = np.array([-1, -1, -1, -1, -1, 1, 0])
COMMON = (FULLY_WOUND, ROPE_UNWOUND, STALLED, SLACK)


# -- right-hand sides (scalar code: plain Python for scipy, compiled by numba) -------------------
def acc_ex1(t, x, v, mode, P):
    """Case 1, eq. 3.6: (m + Mb/2) r a = M - r ms g."""
    m, r = P[MASS], P[R]
    return (P[M] - r * (m - m / P[L] * x) * P[G]) / ((m + P[MB] / 2) * r)


def acc_ex2(t, x, v, mode, P):
    """Case 2: eq. 3.10 on the ground (hanging length h, momentum flux rho v^2), case 1 once
    the rope end is off the ground."""
    if mode == 1:
        return acc_ex1(t, x, v, mode, P)
    rho, r, h = P[MASS] / P[L], P[R], P[X]
    return (P[M] - r * rho * h * P[G] - r * rho * flux_ex2(v, P)) / ((P[MB] / 2 + rho * x + rho * h) * r)


def flux_ex2(v, P):
    """The lifted rope's momentum flux per linear density (m^2/s^2): v |v| (flux=paper) or
    max(v, 0)^2 (flux=pickup)."""
    if P[FLUX] != 0.0:
        return v * abs(v)
    return max(v, 0.0) ** 2


def acc_ex3(t, x, v, mode, P):
    """Case 3, eq. 3.24 (bending = true, inertia = paper): J/r a + Mg = M - r S with
    r(x) = sqrt(gr x / pi + r0^2) and Mg = ms r'' (l - x)/2, solved for a."""
    l, m, r0, gr = P[L], P[MASS], P[R], P[X]
    rho = m / l
    ms, mb = m - rho * x, rho * x
    r = math.sqrt(gr * x / PI + r0 * r0)
    r_x = gr / (2 * PI * r)
    r_xx = -gr * gr / (4 * PI * PI * r ** 3)
    J = (P[MB] * r * r + mb * (r * r - r0 * r0)) / 2
    arm = ms * (l - x) / 2
    return (P[M] - r * ms * P[G] - arm * r_xx * v * v) / (J / r + arm * r_x + r * ms)


def acc_ex4(t, x, v, mode, P):
    """Case 4, eq. 3.33: the Coriolis terms cancel, (Mb + m) r a = M - ms g r, r = r0 + alpha t."""
    m = P[MASS]
    r = P[R] + P[X] * t
    return (P[M] - r * (m - m / P[L] * x) * P[G]) / ((P[MB] + m) * r)


def extra_none(t, x, v, mode, P):
    """f = 0: no force per hanging mass beyond gravity and inertia."""
    return 0.0


def extra_ex2(t, x, v, mode, P):
    """Case 2 on the ground: f = flux / h (N/kg); 0 once the rope end is off the ground."""
    if mode == 1:
        return 0.0
    return flux_ex2(v, P) / P[X]


def omega_none(t, x, v, P):
    """No drum_reversed event in this case: a guard that never crosses."""
    return 1.0


def omega_ex4(t, x, v, P):
    """Case 4, eq. 3.32: omega = (v r - x alpha) / r^2 (rad/s)."""
    r = P[R] + P[X] * t
    return (v * r - x * P[X]) / (r * r)


def guard(event, x, v, a, f, w, P):
    """The guard of ``event`` (an index into :data:`EVENTS`) at the state (x, v), with the
    acceleration ``a``, the force per hanging mass ``f`` and the drum's angular velocity
    ``w`` (only the guards that need them read them)."""
    if event == FULLY_WOUND:
        return x - P[L]
    if event == ROPE_UNWOUND:
        return x
    if event == STALLED:
        return v
    if event == SLACK:
        return a + P[G] + f
    if event == DRUM_REVERSED:
        return w
    return x - (P[L] - P[X])  # ground_cleared, ground_touched: x = l - h


@dataclass(frozen=True)
class Spec:
    """One case: its scalar functions and the events watched in each mode."""

    acc: Callable
    extra: Callable
    omega: Callable
    modes: tuple


SPECS = {
    "ex1": Spec(acc_ex1, extra_none, omega_none, (COMMON,)),
    "ex2": Spec(acc_ex2, extra_ex2, omega_none, (COMMON + (GROUND_CLEARED,), COMMON + (GROUND_TOUCHED,))),
    "ex3": Spec(acc_ex3, extra_none, omega_none, (COMMON,)),
    "ex4": Spec(acc_ex4, extra_none, omega_ex4, (COMMON + (DRUM_REVERSED,),)),
}
#: the options written here (case 2 may also take flux=pickup)
DEFAULT_OPTIONS = {"ex1": {"differentiate_inertia": False}, "ex2": {"flux": "paper"},
                   "ex3": {"bending": True, "inertia": "paper"}, "ex4": {}}


def vector(case: str, p: dict, options: dict | None = None) -> np.ndarray:
    """The parameter vector P of ``case`` from a full parameter mapping (every name of the
    case, as ``Model.resolve`` gives it) and its options."""
    options = {**DEFAULT_OPTIONS[case], **(options or {})}
    if case == "ex2" and options["flux"] in ("paper", "pickup"):
        flux = 1.0 if options["flux"] == "paper" else 0.0
    elif options == DEFAULT_OPTIONS[case]:
        flux = 0.0
    else:
        raise ValueError(f"{case}: options {options} are not written here")
    extra = EXTRA[case]
    return np.array([p["M"], p["l"], p["m"], p["Mb"], p[RADIUS[case]], p["g"], p["x0"], p["v0"],
                     0.0 if extra is None else p[extra], flux], dtype=float)


def start_mode(case: str, P) -> int:
    """The mode a run starts in: case 2 on the ground below x = l - h, hanging above it; at
    x0 = l - h, the phase its motion heads into (sign of v0, from rest that of a)."""
    if case != "ex2":
        return 0
    gap = P[X0] - (P[L] - P[X])
    if gap == 0:
        gap = P[V0] if P[V0] != 0 else acc_ex2(0.0, P[X0], 0.0, 0, P)
    return 1 if gap > 0 else 0


# -- scipy -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Problem:
    """A case for ``solve_ivp``: per mode, the right-hand side and the events; the start mode."""

    phases: tuple
    start: int


def make_problem(case: str, p: dict, options: dict | None = None):
    """(problem, y0) for :func:`scipy_run`: each phase is (rhs, events), events as in the package.
    (P as a tuple of Python floats: numpy scalars would make every call several times slower.)"""
    P = tuple(vector(case, p, options).tolist())
    spec = SPECS[case]
    acc = spec.acc
    phases = []
    for mode, watched in enumerate(spec.modes):
        def rhs(t, y, mode=mode):
            return np.array([y[1], acc(t, y[0], y[1], mode, P)])
        phases.append((rhs, [_event(spec, e, mode, P) for e in watched]))
    return Problem(tuple(phases), start_mode(case, P)), np.array([P[X0], P[V0]])


def _event(spec: Spec, e: int, mode: int, P):
    """A solve_ivp event function for event ``e`` in ``mode``."""
    acc, extra, omega = spec.acc, spec.extra, spec.omega
    if e == SLACK:
        def fun(t, y):
            x, v = y
            return guard(e, x, v, acc(t, x, v, mode, P), extra(t, x, v, mode, P), 0.0, P)
    elif e == DRUM_REVERSED:
        def fun(t, y):
            return guard(e, y[0], y[1], 0.0, 0.0, omega(t, y[0], y[1], P), P)
    else:
        def fun(t, y):
            return guard(e, y[0], y[1], 0.0, 0.0, 0.0, P)
    fun.direction, fun.terminal, fun.__name__ = float(DIRECTION[e]), bool(KIND[e] != 0), EVENTS[e]
    fun.target = int(TARGET[e])
    return fun


def scipy_run(problem: Problem, y0, t_end, method, n_points=400, rtol=1e-10, atol=1e-12,
              max_switches=1000):
    """Integrate from the start mode, switching modes at switch events; returns
    (t_final, y_final, events, nfev, njev, nlu, status), ``events`` as (name, t) in order.
    A recorded event exactly at the start of a phase (a run from rest: v = 0) is no crossing,
    as in the package; a terminal one there ends the run at once."""
    t0, y, events, mode = 0.0, np.asarray(y0, float), [], problem.start
    nfev = njev = nlu = 0
    grid = np.linspace(0.0, t_end, n_points + 1)
    for _ in range(max_switches):
        rhs, evs = problem.phases[mode]
        sol = solve_ivp(rhs, (t0, t_end), y, method=method, rtol=rtol, atol=atol, events=evs,
                        t_eval=grid[grid > t0])
        nfev, njev, nlu = nfev + sol.nfev, njev + sol.njev, nlu + sol.nlu
        if sol.status < 0:
            raise RuntimeError(f"{method}: {sol.message}")
        fired = sorted((float(te[0]), e.__name__, ye[0], e.target) for e, te, ye in
                       zip(evs, sol.t_events, sol.y_events) if te.size and e.terminal)
        for e, te in zip(evs, sol.t_events):
            events += [(e.__name__, float(t)) for t in te if not e.terminal and t > t0]
        events.sort(key=lambda item: item[1])
        if not fired:
            return t_end, sol.y[:, -1], events, nfev, njev, nlu, "t_end"
        t_ev, name, y, target = fired[0]
        events.append((name, t_ev))
        if target < 0:
            return t_ev, y, events, nfev, njev, nlu, name
        t0, mode = t_ev, target
    return t0, y, events, nfev, njev, nlu, "failed"
