"""What the characterisations of the threshold torque share (:mod:`winchocp.thresholds`).

:class:`Search` is one threshold computation: the kernel, the parameter values, the search
range and the counts of integrator calls and Newton iterations.  It builds the parameter
vector with the torque replaced, makes the integrator calls, and gives the static torque,
the pieces of [x0, l] between mode switches, the largest gravity torque, and the checks on
the search range and on the rope tension.  Each characterisation subclasses it
(:class:`~winchocp.thresholds.xdomain.XDomainSearch`,
:class:`~winchocp.thresholds.timedomain.TimeDomainSearch`) and returns a :class:`Solution`.
:class:`Crossing`, :func:`bisect` and :func:`golden_max` are the scalar helpers of the
searches.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import InfeasibleError, IntegrationError
from ..numerics import captured_stderr
from .kernel import Kernel

#: how to widen the search range, added to the messages that reach its end
WIDER = "; max_torque (--max-torque) widens the search range"


@dataclass(frozen=True, kw_only=True, eq=False)
class Solution:
    """A solved characterisation G(M*) = 0; one subclass per characterisation, named by
    ``method`` (``static``, ``x-domain``, ``time-domain``: the names users see).

    ``threshold`` is M* (N m); ``sensitivities`` dM*/dtheta in the order of the kernel's
    ``names`` (the entry of M itself included); ``touching_x`` the touching point (m; in the
    time domain the state x(T) at the horizon); ``residual`` the size of G(M*) (m^2/s^2 in
    the x-domain, m/s in the time domain); ``error`` the estimated absolute error of M*
    (N m); ``touching_sensitivities`` dx*/dtheta (x-domain only) and ``horizon`` the late
    time T (s; time domain only).
    """

    #: the name of the characterisation
    method: ClassVar[str] = ""
    #: time of the touching point (s); None where it is only approached as t -> infinity
    touching_t: ClassVar[float | None] = None

    threshold: float
    sensitivities: np.ndarray
    touching_x: float
    residual: float
    error: float
    touching_sensitivities: np.ndarray | None = None
    horizon: float | None = None

    def characterisation(self) -> str:
        """The solved G(M) = 0 in words (:attr:`ThresholdResult.characterisation`)."""
        raise NotImplementedError

    def passage_time(self, rel: float) -> float:
        """Time scale (s) of the runs at M*(1 -+ ``rel``): sizes the verification runs."""
        raise NotImplementedError

    def trajectory(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, x, v) at points of the threshold trajectory (s, m, m/s), for the slack check."""
        raise NotImplementedError


@dataclass(frozen=True, kw_only=True, eq=False)
class SurveyedSolution(Solution):
    """A solution of an autonomous case, with the survey of w = v^2 at M*: ``survey_x`` (m),
    ``survey_w`` (m^2/s^2) and ``survey_wM`` = dw/dM (m^2/s^2 per N m) on the grid."""

    survey_x: np.ndarray
    survey_w: np.ndarray
    survey_wM: np.ndarray

    def reached(self) -> np.ndarray | slice:
        """The survey points that the threshold trajectory passes (all of them here)."""
        return slice(None)

    def passage_time(self, rel: float) -> float:
        """Time (s) to wind the rope at M*(1 + ``rel``), from the survey: sum dx / sqrt(w)
        (NaN where w does not stay positive)."""
        x, w, wM, M = self.survey_x, self.survey_w, self.survey_wM, self.threshold
        x, w = np.concatenate([[x[0] - (x[1] - x[0])], x]), np.concatenate([[0.0], w + rel * M * wM])
        mid = 0.5 * (w[1:] + w[:-1])
        return float(np.sum(np.diff(x) / np.sqrt(np.maximum(mid, 1e-300)))) if np.all(mid > 0) else math.nan

    def trajectory(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        keep = self.reached()
        x, v = self.survey_x[keep], np.sqrt(np.maximum(self.survey_w[keep], 0.0))
        return np.zeros_like(x), x, v


@dataclass(frozen=True, eq=False)
class Crossing:
    """Per survey point ``x`` (m), the torque (N m) at which w, affine in M, would touch zero
    there (``torques``: M - w / w_M where w grows with M, -inf elsewhere), and the index
    ``k`` of the largest."""

    x: np.ndarray
    torques: np.ndarray
    k: int

    @classmethod
    def of(cls, x: np.ndarray, M: float, w: np.ndarray, wM: np.ndarray) -> "Crossing":
        """The crossing torques of a survey of w and dw/dM at torque M (N m)."""
        Mc = np.where(wM > 0, M - w / np.where(wM > 0, wM, 1.0), -np.inf)
        return cls(x, Mc, int(np.argmax(Mc)))

    @property
    def torque(self) -> float:
        """The largest crossing torque (N m)."""
        return self.torques[self.k]

    def newton_start(self, x0: float, l: float) -> tuple[float, float, float, float]:
        """(M, X, xa, xb): the start of Newton on the touching point at the largest crossing,
        with the bracket (xa, xb) of x* two survey points either side (m; [x0, l] at the ends)."""
        xs, k = self.x, self.k
        return self.torque, xs[k], xs[k - 2] if k >= 2 else x0, xs[k + 2] if k + 2 < xs.size else l


class Search:
    """One threshold computation: integrator calls are counted in ``calls``, Newton steps in
    ``iterations``, the iterates of M in ``history``.

    ``K``: the kernel; ``values``: the checked parameter values (:func:`threshold_inputs`);
    ``max_torque``: the upper end of the search range (N m); ``htol``: the relative horizon
    error allowed in the time domain.  The subclasses set ``interval_unit`` (the unit of the
    independent variable in messages) and implement :meth:`solve`.
    """

    interval_unit = ""

    def __init__(self, K: Kernel, values: dict, max_torque: float, htol: float):
        self.K, self.values, self.max_torque, self.htol = K, values, max_torque, htol
        self.calls, self.iterations, self.history = 0, 0, []
        self.x0, self.l = values["x0"], values["l"]
        self.parts = self.pieces()

    def solve(self, start=None) -> Solution:
        """The threshold, warm-started from ``start`` (a previous ThresholdResult) if given."""
        raise NotImplementedError

    def failure_time(self, hi: float) -> float:
        """The time (s) an integration failure on [lo, hi] is reported at (NaN: unknown)."""
        return math.nan

    def p(self, M: float, mode: int = 0) -> np.ndarray:
        """The DAE parameter vector at torque M (N m) in ``mode``."""
        return np.array(self.K.model.p_vector(self.values, mode, M=M), dtype=float)

    def integrate(self, dirs, grid, y0, M, mode, lo, hi):
        """Y (ny, N) and dY/dtheta (nd, ny, N) of one CVODES run from y0 over s in [0, 1]
        (the kernel's integrator ``(dirs, grid)``; xi = lo + s (hi - lo))."""
        F, seed, nd = self.K.integrators[dirs, grid]
        ny = self.K.ny
        S0 = seed.reshape(ny, nd, order="F").copy()
        self.calls += 1
        try:
            with captured_stderr():  # CasADi's warnings go into the error, not onto the terminal
                out = np.array(F(x0=np.concatenate([y0, S0.reshape(-1, order="F")]),
                                 p=np.concatenate([self.p(M, mode), [lo, hi]]))["xf"])
        except RuntimeError as err:
            raise IntegrationError(f"{self.K.model.name} threshold: integrator failed at M = {M:.12g} N m "
                                   f"on [{lo:g}, {hi:g}] {self.interval_unit}: {str(err).splitlines()[-1]}",
                                   self.failure_time(hi)) from None
        return out[:ny], out[ny:].reshape(nd, ny, -1)

    def predict(self, start, derivs=None) -> float:
        """Tangent step from a previous result: sum_k d(.)/dp_k (p_k - p_k,prev)."""
        derivs = start.sensitivities if derivs is None else derivs
        return sum(s * (self.values[k] - start.params[k]) for k, s in derivs.items() if math.isfinite(s))

    # -- the static torque ----------------------------------------------------------------
    def static(self, mode):
        """M_s with a(x0, v=0; M_s) = 0 (a is affine in M) and dM_s/dp = -a_p/a_M."""
        a0, ap = (np.array(v, dtype=float).ravel() for v in self.K.rest(self.x0, self.p(0.0, mode)))
        with np.errstate(all="ignore"):
            Ms = -a0[0] / ap[self.K.iM]
        if not (math.isfinite(Ms) and math.isfinite(ap[self.K.iM])):  # m = 1e300: ms g r overflows
            raise InfeasibleError("M", f"the static torque at the start is {Ms:g} N m: these parameter "
                                  "values overflow double precision")
        a1, ap1 = (np.array(v, dtype=float).ravel() for v in self.K.rest(self.x0, self.p(Ms, mode)))
        # a is affine in M in every case; a residual at M_s means that double precision cannot
        # resolve it (case 4 with m = 1e30: da/dM = 1e-16 is round-off)
        if abs(a1[0]) > 1e-9 * (abs(a0[0]) + abs(ap[self.K.iM] * Ms) + 1.0):
            raise InfeasibleError("M", "the torque that balances gravity at the start cannot be resolved "
                                  "in double precision for these parameter values")
        return Ms, -ap1[: self.K.np] / ap1[self.K.iM]  # dM_s/dp at M_s

    def static_torque(self) -> float:
        """ms(x0) g r(x0) (N m), the torque that balances gravity at the start."""
        return self.static(self.parts[0][2])[0]

    def static_max(self):
        """max over x in [x0, l] of the gravity torque ms g r at rest (t = 0), N m."""
        xs = np.linspace(self.x0, self.l, 401)
        vals = self.evaluate("gravity_torque", xs, 0.0)
        k = int(np.argmax(vals))
        if k in (0, len(xs) - 1):
            return float(vals[k])
        best = golden_max(lambda x: float(self.evaluate("gravity_torque", x, 0.0)[0]),
                          xs[k - 1], xs[k + 1], 1e-10)
        return max(vals[k], best)

    def torque_scale(self, static_max: float) -> float:
        """A torque of the threshold's order, to size the default search range: the static
        maximum of the gravity torque at t = 0."""
        return static_max

    # -- the pieces of [x0, l] between mode switches ------------------------------------------
    def pieces(self):
        """[(x_a, x_b, mode, dx_a/dp, dx_b/dp)] covering [x0, l], split at the mode guard."""
        zero = np.zeros(self.K.np)
        if self.K.guard is None:
            return [(self.x0, self.l, 0, zero, zero)]
        g = lambda x: float(self.K.guard(x, self.p(0.0))[0])
        xs = np.linspace(self.x0, self.l, 257)
        gs = np.array(self.K.mapped("guard", xs.size)(xs[None, :], self.p(0.0))[0]).ravel()
        roots = [bisect(g, xs[i], xs[i + 1], 1e-14) for i in range(len(xs) - 1) if gs[i] * gs[i + 1] < 0]
        roots += [xs[i] for i in range(1, len(xs) - 1) if gs[i] == 0.0]
        bounds, out = [self.x0] + sorted(roots) + [self.l], []
        for i, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
            d = []
            for k, xb in enumerate((a, b)):
                if 0 < i + k < len(bounds) - 1:
                    _, gx, gp = (np.array(v, dtype=float).ravel() for v in self.K.guard(xb, self.p(0.0)))
                    d.append(-gp[: self.K.np] / gx[0])
                else:
                    d.append(zero)
            out.append((a, b, int(g(0.5 * (a + b)) > 0), d[0], d[1]))
        return out

    def modes(self, x):
        """Mode index at each x (the piece containing it)."""
        ends = np.array([pc[1] for pc in self.parts])
        idx = np.minimum(np.searchsorted(ends, x, side="left"), len(ends) - 1)
        return np.array([pc[2] for pc in self.parts])[idx]

    def evaluate(self, name, x, M, *args):
        """A kernel function at many points at once (mapped), p per point with its mode."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        P = self.K.model.p_matrix(self.values, np.full(x.size, M, dtype=float))
        P[-1] = self.modes(x)
        return np.array(self.K.mapped(name, x.size)(*args, x[None, :], P)).ravel()

    # -- checks -------------------------------------------------------------------------------
    def check_range(self, M: float, *, solved: bool = False) -> None:
        """InfeasibleError if the torque M (N m) lies beyond the search range; ``solved``: M
        is the solution (the message names it)."""
        if M > self.max_torque:
            if solved:
                raise InfeasibleError("M", f"the threshold {M:.6g} N m exceeds the search range "
                                      f"(max_torque = {self.max_torque:g} N m)")
            raise InfeasibleError("M", f"the threshold exceeds the search range "
                                  f"(> {self.max_torque:g} N m){WIDER}")

    def slack_check(self, solution: Solution) -> None:
        """InfeasibleError if the tension S turns negative on the threshold trajectory."""
        t, x, v = solution.trajectory()
        M = solution.threshold
        taut = self.evaluate("taut", x, M, t[None, :], v[None, :]) if x.size else x
        if taut.size and taut.min() < 0:
            j = int(np.argmin(taut))
            raise InfeasibleError("M", f"the rope goes slack (S < 0) at x = {x[j]:.6g} m on the threshold "
                                  f"trajectory (M = {M:.10g} N m): the rigid-rope model is invalid there")


def resolvable(a: float, b: float, xtol: float) -> bool:
    """Is [a, b] still wider than ``xtol`` and than the spacing of doubles there?  (At
    x ~ 1e28, where doubles are ~2e12 apart, a fixed xtol of 1e-10 m is never reached: case 3
    with l = 1e30.)"""
    return b - a > max(xtol, 4 * np.finfo(float).eps * max(abs(a), abs(b)))


def bisect(f, a: float, b: float, xtol: float) -> float:
    """Root of f on [a, b] (a sign change) by bisection."""
    fa = f(a)
    while resolvable(a, b, xtol):
        c = 0.5 * (a + b)
        fc = f(c)
        if fc == 0:
            return c
        if (fc < 0) == (fa < 0):
            a, fa = c, fc
        else:
            b = c
    return 0.5 * (a + b)


def golden_max(f, a: float, b: float, xtol: float) -> float:
    """Largest value of a unimodal f on [a, b] by golden-section search."""
    q = (math.sqrt(5) - 1) / 2
    c, d = b - q * (b - a), a + q * (b - a)
    fc, fd = f(c), f(d)
    while resolvable(a, b, xtol):
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - q * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + q * (b - a)
            fd = f(d)
    return max(fc, fd)
