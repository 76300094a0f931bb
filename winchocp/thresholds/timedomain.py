"""The time-domain characterisation of the threshold torque (:mod:`winchocp.thresholds`).

For a case explicit in t (case 4, eq. 3.33; docs/model.md, "Threshold torque"):
``G(M) = v(T; M)`` at a late time T.  In case 4 no finite-time tangency exists: wherever
v = a = 0, v'' = da/dt = -M alpha / (r^2 (Mb + m)) < 0, so min_t v(t; M) only tends to 0 as
M -> M*+ (with t_min -> infinity).  The threshold trajectory follows the moving equilibrium
ms g r(t) = M to x -> l; the roots M_T converge like exp(-lambda T) (lambda: growth rate of
the unstable mode) and T is raised until the extrapolated change is below ``htol`` M*
(Newton safeguarded by a sign bracket).

Units: M in N m, t and T in s, x in m, v in m/s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import ConvergenceError, InfeasibleError, IntegrationError
from .search import WIDER, Search, Solution


@dataclass(frozen=True, kw_only=True, eq=False)
class TimeDomainSolution(Solution):
    """M* = the converged root of v(T; M) at the horizon ``horizon`` T (s); the survey at M*
    over [0, T]: ``survey_t`` (s), ``survey_x`` (m), ``survey_v`` (m/s)."""

    method: ClassVar[str] = "time-domain"

    survey_t: np.ndarray
    survey_x: np.ndarray
    survey_v: np.ndarray

    def characterisation(self) -> str:
        return (f"G(M) = v(T; M) at T = {self.horizon:.4g} s: v -> 0 only as t -> infinity "
                "along the moving equilibrium ms g r(t) = M (no finite-time tangency)")

    def passage_time(self, rel: float) -> float:
        """The horizon T: the time scale on which the runs near M* leave the moving
        equilibrium (case 4 with g = 1e-6: T = 1.3e5 s, while 5 model spans x 100 = 1e4 s
        would end both verification runs at t_end)."""
        return float(self.horizon)

    def trajectory(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.survey_t, self.survey_x, self.survey_v


class TimeDomainSearch(Search):
    """The threshold of a case explicit in t (kernel kind ``time``)."""

    interval_unit = "s"

    def failure_time(self, hi: float) -> float:
        return hi

    def first_horizon(self, Ms) -> float:
        """23 / lambda (s), lambda the growth rate of the unstable mode at rest at x0 under the
        static torque Ms (N m): exp(-lambda T) ~ 1e-10."""
        A = np.array(self.K.linear(0.0, [self.x0, 0.0], self.p(Ms)))
        if not np.all(np.isfinite(A)):  # alpha = 1e200: numpy's eigvals would raise LinAlgError
            raise InfeasibleError("M", "the dynamics at the start overflow double precision for these "
                                  "parameter values")
        lam = max(np.linalg.eigvals(A).real)
        return 23.0 / lam if lam > 0 else 2.0 * self.K.model.t_end

    def torque_scale(self, static_max: float) -> float:
        """A torque of the threshold's order, to size the default search range: the larger of
        the static maximum of the gravity torque at t = 0 and the gravity torque at x0 at the
        end of the first horizon (the radius grows with t: at t = 0 alone, case 4 with
        alpha = 50 would have the range [19.6, 1962] N m for M* = 2765)."""
        t = self.first_horizon(self.static(0)[0])
        return max(static_max, float(self.K.gravity_torque_at(t, self.x0, self.p(0.0))))

    def survey(self, M, T):
        """t, x, v and dv/dM on the grid over [0, T] at torque M (one call)."""
        Y, S = self.integrate("survey", "grid", [self.x0, self.values["v0"]], M, 0, 0.0, T)
        return T * np.linspace(0, 1, self.K.n)[1:], Y[0], Y[1], S[0, 1]

    def newton(self, M, T, tol=1e-12):
        """Newton on G(M) = v(T; M), safeguarded by the bracket of signs seen so far.

        Stops when the step is below ``tol`` M, or below 1e-9 M and no longer shrinking
        (the integration noise of v(T) amplified by the unstable mode sets the floor).
        Returns M, the size of v(T) at the last evaluation and the last step in M.
        """
        lo, hi, prev = -math.inf, math.inf, math.inf
        for _ in range(60):
            Y, S = self.integrate("survey", "end", [self.x0, self.values["v0"]], M, 0, 0.0, T)
            v, vM = Y[1, -1], S[0, 1, -1]
            if v < 0:
                lo = max(lo, M)
            else:
                hi = min(hi, M)
            self.iterations += 1
            self.history.append(M)
            if v == 0.0:
                return M, 0.0, 0.0
            Mn = M - v / vM if vM > 0 else math.nan
            if not lo <= Mn <= hi:
                Mn = 0.5 * (lo + hi) if math.isfinite(lo + hi) else (2 * M if v < 0 else 0.5 * M)
            dM, M = Mn - M, Mn
            if abs(dM) <= tol * abs(M) or 2 * prev >= abs(dM) > prev * 0.5 and abs(dM) <= 1e-9 * abs(M):
                return M, abs(v), abs(dM)
            prev = abs(dM)
        raise ConvergenceError("threshold: Newton did not converge", T)

    def _first_guess(self, Ms, T, start):
        """(Ts, M): the first horizon (s) and torque (N m) of Newton.  From a previous
        time-domain result ``start``, its horizon and the tangent prediction; else 2 Ms and
        one Newton step from a survey, on a horizon halved until the integration stays in
        the model's domain (far from M* the state may leave it)."""
        if start is not None and start.method == TimeDomainSolution.method:  # continuation
            return start.horizon, start.threshold + self.predict(start)
        Ts, M = T, 2.0 * Ms
        for attempt in range(6):
            try:
                t, x, v, vM = self.survey(M, Ts)
                break
            except IntegrationError:
                if attempt == 5:
                    raise
                Ts *= 0.5
        return Ts, M - v[-1] / vM[-1] if vM[-1] > 0 else M

    def solve(self, start=None) -> TimeDomainSolution:
        """Newton on v(T; M) = 0, continued in the horizon T until the roots have converged.

        T starts at 23/lambda (lambda: growth rate of the unstable mode at the start), so that
        exp(-lambda T) ~ 1e-10; it is raised (by at most 1.5x per step, so that the trajectory
        of the previous root stays near the model's domain) until the extrapolated change of
        the root is below htol M* and lambda T >= 20 also for the sensitivities.
        """
        Ms, _ = self.static(0)
        T = self.first_horizon(Ms)
        Ts, M = self._first_guess(Ms, T, start)
        i1, i2 = -1 - (self.K.n - 1) // 8, -1 - (self.K.n - 1) // 4
        for _ in range(30):
            if not Ms <= M <= self.max_torque:
                raise InfeasibleError("M", f"no threshold in [{Ms:g}, {self.max_torque:g}] N m{WIDER}")
            M, res, step = self.newton(M, Ts, 1e-12 if Ts >= T else 1e-9)
            if Ts < T:
                Ts = min(T, 1.5 * Ts)
                continue
            t, x, v, vM = self.survey(M, T)  # roots for shorter horizons: M - v(t)/v_M(t)
            Mc = M - v / vM
            d1, d0 = Mc[-1] - Mc[i1], Mc[i1] - Mc[i2]
            q = d1 / d0 if d0 != 0 else 0.0
            err = abs(d1) * q / (1 - q) if 0 <= q < 0.5 else abs(d1)
            # v(t; M) < 0 before T would mean Mc(t) > M (x >= l before T would make v(T) > 0);
            # judged on Mc, not on the raw late state, which carries the amplified integration error
            if np.any(Mc[:-1] > M * (1 + 1e-9)):
                raise InfeasibleError("M", f"the threshold trajectory at M = {M:.10g} N m stalls before "
                                      f"the horizon T = {T:g} s (finite-time tangency, not supported)")
            rate = math.log(vM[-1] / vM[i1]) / (t[-1] - t[i1]) if vM[-1] > vM[i1] > 0 else 0.0
            if err <= self.htol * M and rate * T >= 20:
                break
            grow = 20 / (rate * T) if rate > 0 else 1.5
            if 0 < q < 0.5 and err > self.htol * M:
                grow = max(grow, 1 + math.log(err / (0.1 * self.htol * M)) / (-math.log(q) * 8))
            T = Ts = T * min(1.5, max(grow, 1.05))
            M = M + (d1 * q / (1 - q) if 0 < q < 0.5 else 0.0)
        else:
            raise ConvergenceError("threshold: the late-time roots did not converge", T)
        Y, S = self.integrate("full", "end", [self.x0, self.values["v0"]], M, 0, 0.0, T)
        dG = S[:, 1, -1]
        return TimeDomainSolution(threshold=M, sensitivities=-dG / dG[self.K.iM], touching_x=float(x[-1]),
                                  residual=res, error=err + step, horizon=T, survey_t=t, survey_x=x,
                                  survey_v=v)
