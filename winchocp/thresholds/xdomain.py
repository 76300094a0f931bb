"""The x-domain characterisation of the threshold torque (:mod:`winchocp.thresholds`).

For an autonomous case (docs/model.md, "Threshold torque"; eq. 3.24/3.25), x is the
independent variable while v > 0: w = v^2 obeys ``dw/dx = 2 a(x, v)`` and, because
a = A(x) + B(x) v^2 (checked), the linear ODE ``dw/dx = 2 (A + B w)`` with w(x0) = 0.
``G(M) = min_x w(x; M)``; at the root w = dw/dx = 0 at x*, an unstable equilibrium that the
threshold trajectory approaches as t -> infinity.  w is affine in M, so
Mc(x) = M - w(x; M)/w_M(x) is the torque that makes w(x) vanish and M* = max_x Mc: a survey
on a grid seeds Newton on [w(x*), dw/dx(x*)] = 0 with M eliminated (safeguarded by a bracket
on x*); a second survey at M* confirms that x* is the global minimum.  Where no torque above
the static one makes w touch zero, the threshold is static
(:mod:`winchocp.thresholds.static`).

Units: M in N m, x in m, w in m^2/s^2.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import ConvergenceError, IntegrationError
from .search import Crossing, Search, Solution, SurveyedSolution
from .static import static_or_crossing


@dataclass(frozen=True, kw_only=True, eq=False)
class XDomainSolution(SurveyedSolution):
    """M* = max_x Mc(x), touched at x* as t -> infinity; ``touching_sensitivities`` dx*/dp."""

    method: ClassVar[str] = "x-domain"

    def characterisation(self) -> str:
        return ("G(M) = min over x of w(x; M), w = v^2 with x as independent variable "
                "(dw/dx = 2 a); at x* w = dw/dx = 0, an equilibrium reached as t -> infinity")

    def reached(self) -> np.ndarray:
        """The survey points up to the touching point x*."""
        return self.survey_x <= self.touching_x


class XDomainSearch(Search):
    """The threshold of an autonomous case (kernel kind ``x``): static or x-domain."""

    interval_unit = "m (x-domain)"

    def survey(self, M):
        """w and dw/dM on the grid over [x0, l] at torque M (one call per piece)."""
        xs, ws, wm = [], [], []
        w, dw = 0.0, 0.0
        for a, b, mode, _, _ in self.parts:
            Y, S = self.integrate("survey", "grid", [w], M, mode, a, b)
            xs.append(a + (b - a) * np.linspace(0, 1, self.K.n)[1:])
            ws.append(Y[0])
            wm.append(S[0, 0] * dw + S[1, 0])
            w, dw = Y[0, -1], wm[-1][-1]
        return np.concatenate(xs), np.concatenate(ws), np.concatenate(wm)

    def w_at(self, M, X, full=False):
        """w(X; M) with dw/dM (or, ``full``, dw/dp for every physical p), and the mode at X."""
        w, dw = 0.0, np.zeros(self.K.np if full else 1)
        for a, b, mode, da, db in self.parts:
            end = min(b, X)
            Y, S = self.integrate("full" if full else "survey", "end", [w], M, mode, a, end)
            S = S[:, 0, -1]
            if full:
                dbb = db if X > b else np.zeros_like(db)
                dw = S[0] * dw + S[1: 1 + self.K.np] + S[-2] * da + S[-1] * dbb
            else:
                dw = S[0] * dw + S[1]
            w = Y[0, -1]
            if X <= b:
                return w, dw, mode
        return w, dw, mode

    def newton(self, M, X, xa=None, xb=None, maxiter: int = 60):
        """Newton on (M, x*) for [w(x*), dw/dx(x*)] = 0, x* kept in the bracket (xa, xb).

        Returns M*, x*, the size of w at the last evaluation and the last step in M.
        """
        xa, xb = self.x0 if xa is None else xa, self.l if xb is None else xb
        for _ in range(maxiter):
            w, wM, mode = self.w_at(M, X)
            self.iterations += 1
            self.history.append(M)
            # w is affine in M (exact for these models): w(X; Mc) = 0 at Mc = M - w/w_M.  On that
            # curve Mc(X) is maximal at x*: Newton on Mc'(X) = -w'/w_M = 0, with
            # Mc'' = -(w'' - 2 w' dw_M/dX / w_M)/w_M (w' = dw/dx, w'' = d(w')/dx, dw_M/dX = d(w')/dM)
            Mc = M - w / wM[0]
            f, fx, fw, fp = (np.array(v, dtype=float).ravel() for v in self.K.fq(X, 0.0, self.p(Mc, mode)))
            wpM = fw[0] * wM[0] + fp[self.K.iM]
            if f[0] < 0:  # Mc increases: x* lies beyond X
                xa = X
            else:
                xb = X
            dX = -f[0] / (fx[0] + fw[0] * f[0] - 2 * f[0] * wpM / wM[0])
            if not xa < X + dX < xb:  # safeguard: bisect the bracket
                dX = 0.5 * (xa + xb) - X
            dM = Mc - M - 0.5 * f[0] / wM[0] * dX  # Mc(X + dX) for quadratic Mc
            M, X = M + dM, X + dX
            if abs(dM) <= 1e-10 * abs(M) and abs(dX) <= 1e-7 * (self.l - self.x0):
                return M, X, abs(w), abs(dM)
        raise ConvergenceError("threshold: Newton on the touching point did not converge", math.nan)

    def solve(self, start=None) -> Solution:
        """Static or x-domain threshold: survey at M_s, then Newton on the touching point."""
        Ms, dMs = self.static(self.parts[0][2])
        self._check_affine(Ms)
        if start is not None and start.method == XDomainSolution.method:  # continuation: Newton first
            found = self._continue(start, Ms)
            if found is not None:
                return found
        seed = static_or_crossing(self, Ms, dMs)
        if isinstance(seed, Solution):  # static
            return seed
        self.check_range(seed.torque)
        return self.settle(*self.newton(*seed.newton_start(self.x0, self.l)))

    def _check_affine(self, Ms):
        """NotImplementedError unless a = A(x) + B(x) v^2, the form the x-domain needs."""
        for a, b, mode, _, _ in self.parts:
            for x in np.linspace(a, b, 4)[1:-1]:
                for v in (0.3, 1.7):
                    res = float(self.K.affine_residual(x, v, self.p(Ms, mode)))
                    if abs(res) > 1e-8 * (1 + abs(Ms)):
                        raise NotImplementedError(f"{self.K.model.name}: a is not affine in v^2")

    def _continue(self, start, Ms) -> XDomainSolution | None:
        """A few Newton steps from the tangent prediction of a previous x-domain result;
        None if they fail or land on the static torque Ms (N m)."""
        try:
            X = start.touching["x"] + self.predict(start, start.touching_sensitivities)
            # a few steps: a neighbour that has turned static is better found by the survey
            M, X, res, step = self.newton(start.threshold + self.predict(start), X, maxiter=8)
            if M > Ms * (1 + 1e-9):
                return self.settle(M, X, res, step)
        except (IntegrationError, np.linalg.LinAlgError):
            pass
        return None

    def settle(self, M, X, res, step) -> XDomainSolution:
        """Check that x* is the global minimum of w (else restart there); sensitivities."""
        for _ in range(4):
            self.check_range(M)
            xs, w, wM = self.survey(M)
            crossing = Crossing.of(xs, M, w, wM)
            if crossing.torque <= M * (1 + 1e-9):
                break
            M, X, res, step = self.newton(*crossing.newton_start(self.x0, self.l))
        else:
            raise ConvergenceError("threshold: the touching point did not settle", math.nan)
        G, dG, mode = self.w_at(M, X, full=True)
        # implicit function theorem on [w(x*), w'(x*)] = 0: d(M*, x*)/dp; dM*/dp = -G_p/G_M
        f, fx, fw, fp = (np.array(v, dtype=float).ravel() for v in self.K.fq(X, G, self.p(M, mode)))
        F2p = fw[0] * dG + fp[: self.K.np]
        J = np.array([[dG[self.K.iM], f[0]], [F2p[self.K.iM], fx[0] + fw[0] * f[0]]])
        dMX = -np.linalg.solve(J, np.vstack([dG, F2p]))
        return XDomainSolution(threshold=M, sensitivities=-dG / dG[self.K.iM], touching_x=X,
                               residual=max(res, abs(G)), error=step, touching_sensitivities=dMX[1],
                               survey_x=xs, survey_w=w, survey_wM=wM)
