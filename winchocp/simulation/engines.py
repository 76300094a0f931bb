"""How the runs of a batch are integrated: each on its own (lockstep) or stacked into one system.

:func:`~winchocp.simulation.driver.simulate_many` advances the runs of one option set
stretch by stretch; an engine integrates a stretch of all of them, and the short steps
from a grid point to a trial event time that the event location asks for.

- :class:`Lockstep`: one mapped call of the single-run integrator, each run a SUNDIALS
  integration of its own.  The cost of a run is that of a single run: its callbacks
  (a few hundred) and the driver around them.
- :class:`Stacked`: up to :data:`MAX_STACK` runs in one SUNDIALS system (3 states a run, 4
  with IDAS's tension), each run in its own scaled time over the common tau in [0, 1], so
  that a stack takes about the steps of one run and pays the callbacks once.  SUNDIALS
  bounds the root mean square of the weighted errors over the stack, so its tolerances are
  those asked for divided by sqrt(stack size): each run is held to them on its own.

A stack pays for every feature of any of its runs: a run that crosses a bound of the rope
inside an integration (where the stretch equations are clamped, a kink) costs the whole
stack a few steps, and a thousand runs a thousand times that.  The stacked engine therefore
*scouts* first (:meth:`Stacked.scout`): one cheap stacked integration at a loose tolerance
(CVODES, :data:`SCOUT_RTOL`) over the stretch finds the scout interval in which each run
first stops (a terminal event or a mode switch).  The accurate integration then takes
each such run only to the start of that interval, where nothing has happened yet, and the
event is located from there by Newton's method on exact re-integrations as always; the
scout's state at the end of the interval serves only to bracket the crossing.  A wrong
guess costs time, never accuracy: every crossing is still found on the accurate output
grid, and a run whose predicted stop is not confirmed goes on without a prediction.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .. import numerics
from ..errors import ParameterError
from ..models import DAE
from ..numerics import CVODES, Method, buffered
from .integrators import consistent_tension, integrator, pointwise, run_batch, stretch_spec

#: the stack sizes integrators are built for: a batch is padded to the next one (frozen
#: copies of a run: span 0, so that they take no part in the error test)
STACK_SIZES = (16, 64, 256, 1024)
#: most runs in one stacked integration; a larger batch is integrated stack by stack
MAX_STACK = STACK_SIZES[-1]
#: below this many runs a stretch is integrated run by run (a stack of a few runs saves
#: little and pads to 16)
STACK_MIN = 8
#: tolerances of the scouting integration (relative; absolute in m, m/s and J): it only
#: predicts in which scout interval a run stops
SCOUT_RTOL, SCOUT_ATOL = 1e-5, 1e-8
#: scout intervals per stretch: a predicted stop is bracketed to a hundredth of the stretch
SCOUT_INTERVALS = 100
#: the names of the engines, as simulate_many accepts them (``auto``: stacked for a batch
#: of at least STACK_MIN runs of one option set)
ENGINES = ("auto", "stacked", "lockstep")


def get_engine(engine) -> str:
    """``engine`` checked: one of :data:`ENGINES` (any letter case)."""
    name = engine.lower() if isinstance(engine, str) else None
    if name not in ENGINES:
        raise ParameterError("engine", f"{engine!r} is not a batch engine", " or ".join(f"'{e}'" for e in ENGINES))
    return name


class Lockstep:
    """Every run integrated on its own, all runs of a stretch in one mapped call."""

    scouts = False

    def __init__(self, dae: DAE, method: Method, rtol: float, atol: float):
        self.dae, self.method, self.rtol, self.atol = dae, method, rtol, atol

    def integrate(self, n: int, x0: np.ndarray, P: np.ndarray, stats: list | None = None,
                  count_steps: bool = True):
        """B stretches on ``n`` output intervals each: ``x0`` (2, B), ``P`` (P + 2, B); the
        outputs of :func:`~winchocp.simulation.integrators.run_batch`."""
        f = integrator(self.dae, self.method, self.rtol, self.atol, n)
        return run_batch(f, self.dae, self.method, x0, P, stats, count_steps)

    def scout(self, model, runs: list, stretch: float) -> None:
        """Predict where runs stop (the stacked engine only)."""


class Stacked(Lockstep):
    """Up to :data:`MAX_STACK` runs in one SUNDIALS system, scouted first."""

    scouts = True
    exact = True  # tolerances per run, not per stack (False: the scout)

    def integrate(self, n: int, x0: np.ndarray, P: np.ndarray, stats: list | None = None,
                  count_steps: bool = True):
        batch = x0.shape[1]
        if batch < STACK_MIN:
            return super().integrate(n, x0, P, stats, count_steps)
        parts = [self._stack(n, x0[:, s:s + MAX_STACK], P[:, s:s + MAX_STACK],
                             None if stats is None else stats[s:s + MAX_STACK], count_steps)
                 for s in range(0, batch, MAX_STACK)]
        X, Z, W, errors = (list(part) for part in zip(*parts))
        return (np.concatenate(X), None if Z[0] is None else np.concatenate(Z), np.concatenate(W),
                [e for part in errors for e in part])

    def _stack(self, n: int, x0, P, stats, count_steps: bool):
        """One stack: padded to the next of :data:`STACK_SIZES`; a failed stacked call is
        redone run by run (which narrows the failure down to its runs)."""
        live = x0.shape[1]
        size = next(s for s in STACK_SIZES if s >= live)
        # SUNDIALS' error test bounds the root mean square of the weighted errors over the
        # stack: a run's own error may be up to sqrt(size) times the tolerance
        shrink = float(np.sqrt(size)) if self.exact else 1.0
        f = stacked_integrator(self.dae, self.method, self.rtol / shrink, self.atol / shrink, n, size)
        xs, ps = _padded(x0, P, size)
        try:
            xf, zf = _call_stack(f, self.dae, self.method, xs, ps)
        except RuntimeError:
            return super().integrate(n, x0, P, stats, count_steps)
        if stats is not None:
            steps = int(buffered(f).stats().get("nsteps", 0)) if count_steps else 0
            for s in stats:
                s["integrator_calls"] += 1
                s["steps"] += steps
        XW = xf.reshape(size, 3, n)[:live]
        Z = zf.reshape(size, n)[:live] if self.method.algebraic else None
        return XW[:, :2], Z, XW[:, 2], [None] * live

    def scout(self, model, runs: list, stretch: float) -> None:
        """For each run of ``runs`` (not just told to go on unscouted): where its stretch
        would first stop.  A run predicted to stop in a scout interval other than the first
        gets ``max_span`` up to the start of that interval and ``ahead`` = (end of the
        interval, the scout's x and v there, the scout's work over the interval)."""
        cand = [r for r in runs if not r.unscouted]
        for r in runs:
            r.unscouted = False
        if len(cand) < STACK_MIN:
            return
        dae = self.dae
        spans = np.array([r.span(stretch) for r in cand])
        t0 = np.array([r.t for r in cand])
        P = np.column_stack([r.p(model) + [r.t, s] for r, s in zip(cand, spans)])
        x0 = np.column_stack([r.x for r in cand])
        scout = Stacked(dae, CVODES(), max(SCOUT_RTOL, self.rtol), max(SCOUT_ATOL, self.atol))
        scout.exact = False
        X, _, W, errors = scout.integrate(SCOUT_INTERVALS, x0, P)
        if any(e is not None for e in errors):
            return  # no predictions; the accurate integration finds the events
        k = SCOUT_INTERVALS
        T = t0[:, None] + spans[:, None] * (np.arange(k + 1) / k)
        XX = np.concatenate([x0.T[:, :, None], X], axis=2)  # (B, 2, k+1)
        H = _stop_guards(dae, T, XX, P[:-2], [r.mode for r in cand])  # (B, k+1): first stop past 0
        first = _first_stop(H)
        for i, r in enumerate(cand):
            j = first[i]
            if j < 2:  # no stop predicted, or in the first interval: integrated through
                continue
            r.max_span = float(T[i, j - 1] - r.t)
            r.ahead = (float(T[i, j]), XX[i, :, j].copy(), float(W[i, j - 1] - (W[i, j - 2] if j > 1 else 0.0)))


def _padded(x0: np.ndarray, P: np.ndarray, size: int):
    """The stack's initial states (3 size) and parameters ((P + 2) size, column-major): the
    runs, then frozen copies of the first (span 0)."""
    live = x0.shape[1]
    xs = np.zeros((3, size))
    xs[:2, :live], xs[:2, live:] = x0, x0[:, :1]
    ps = np.empty((P.shape[0], size))
    ps[:, :live], ps[:, live:] = P, P[:, :1]
    ps[-1, live:] = 0.0
    return xs, ps


def _call_stack(f: ca.Function, dae: DAE, method: Method, xs: np.ndarray, ps: np.ndarray):
    """The stacked integrator's (xf, zf) for the stack's states and parameters; IDAS gets
    the exact consistent tensions."""
    z0 = consistent_tension(dae, ps[-2], xs[:2], ps[:-2]).ravel() if method.algebraic else None
    if z0 is not None and not np.all(np.abs(z0) < 1e100):
        raise RuntimeError("the consistent tension overflows")
    out = method.call(buffered(f), xs.ravel(order="F"), z0, ps.ravel(order="F"))
    return out[0], (out[1] if method.algebraic else None)


def stacked_integrator(dae: DAE, method: Method, rtol: float, atol: float, n: int, size: int) -> ca.Function:
    """The integrator of ``size`` stacked stretches on ``n`` output intervals (cached): the
    single-run stretch equations mapped over the stack, states [x, v, W] per run (then S
    per run with IDAS), parameters [dae.p, t_start, span] per run, column-major."""
    return numerics.integrator(f"{dae.model.name}_{method.name}_stack{size}_{n}", method,
                               lambda: _stacked_spec(dae, method, size), n, rtol, atol,
                               key=(id(dae), size), owner=dae)


def _stacked_spec(dae: DAE, method: Method, size: int) -> dict:
    spec = stretch_spec(dae, method, coast=True)
    algebraic = method.algebraic
    ins = [spec["t"], spec["x"]] + ([spec["z"]] if algebraic else []) + [spec["p"]]
    outs = [spec["ode"]] + ([spec["alg"]] if algebraic else [])
    one = ca.Function("run", ins, outs)
    tau = ca.SX.sym("tau")
    X = ca.SX.sym("X", 3, size)
    Z = ca.SX.sym("Z", 1, size)
    P = ca.SX.sym("P", spec["p"].numel(), size)
    res = one.map(size)(*([tau, X] + ([Z] if algebraic else []) + [P]))
    stack = {"t": tau, "x": ca.vec(X), "p": ca.vec(P), "ode": ca.vec(res[0] if algebraic else res)}
    if algebraic:
        stack["z"], stack["alg"] = ca.vec(Z), ca.vec(res[1])
    return stack


def _stop_guards(dae: DAE, T: np.ndarray, XX: np.ndarray, P: np.ndarray, modes: list) -> np.ndarray:
    """(B, k+1): the largest of the stopping guards (terminal events and switches out of each
    run's mode), oriented so that >= 0 is past; -inf where a run has none."""
    B, k1 = T.shape
    G = pointwise(dae.guard_values_function, T.ravel(), XX.transpose(1, 0, 2).reshape(2, -1),
                  np.repeat(P, k1, axis=1))[:len(dae.events)].reshape(len(dae.events), B, k1)
    H = np.full((B, k1), -np.inf)
    for e, spec in enumerate(dae.events):
        if spec.action == "continue":
            continue
        h = spec.direction * G[e]
        if spec.action == "switch":
            h = np.where(np.array([m != spec.to_mode for m in modes])[:, None], h, -np.inf)
        H = np.fmax(H, h)
    return H


def _first_stop(H: np.ndarray) -> np.ndarray:
    """Per run: the first column j >= 1 at which a stopping guard is past zero; 0 where
    there is none.  Column 0, the start, does not count: a run starting on a bound (x0 = 0)
    has a guard at zero there whichever way it goes."""
    past = H[:, 1:] >= 0
    return np.where(past.any(axis=1), np.argmax(past, axis=1) + 1, 0)
