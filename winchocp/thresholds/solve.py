"""The three characterisations of the threshold torque (:mod:`winchocp.threshold`):
static, x-domain and time-domain, solved by Newton with the kernel's sensitivities, and the
scalar bisection and golden-section helpers they use.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import ConvergenceError, InfeasibleError, IntegrationError
from ..numerics import captured_stderr
from .kernel import _Kernel

#: how to widen the search range, added to the messages that reach its end
WIDER = "; max_torque (--max-torque) widens the search range"


class _Solve:
    """One threshold computation: integrator calls are counted in ``calls``."""

    def __init__(self, K: _Kernel, values: dict, max_torque: float, htol: float):
        self.K, self.values, self.max_torque, self.htol = K, values, max_torque, htol
        self.p0 = np.array(K.model.p_vector(values, 0), dtype=float)
        self.calls, self.iterations, self.history = 0, 0, []
        self.x0, self.l = values["x0"], values["l"]
        self.parts = self.pieces()

    def p(self, M, mode=0):
        q = self.p0.copy()
        q[self.K.iM], q[-1] = M, mode
        return q

    def integrate(self, dirs, grid, y0, M, mode, lo, hi):
        """Y (ny, N) and dY/dtheta (nd, ny, N) of one CVODES run from y0 over s in [0, 1]."""
        F, seed, nd = self.K.integrators[dirs, grid]
        ny = self.K.ny
        S0 = seed.reshape(ny, nd, order="F").copy()
        self.calls += 1
        try:
            with captured_stderr():  # CasADi's warnings go into the error, not onto the terminal
                out = np.array(F(x0=np.concatenate([y0, S0.reshape(-1, order="F")]),
                                 p=np.concatenate([self.p(M, mode), [lo, hi]]))["xf"])
        except RuntimeError as err:
            unit = "m (x-domain)" if self.K.kind == "x" else "s"
            raise IntegrationError(f"{self.K.model.name} threshold: integrator failed at M = {M:.12g} N m "
                                   f"on [{lo:g}, {hi:g}] {unit}: {str(err).splitlines()[-1]}",
                                   math.nan if self.K.kind == "x" else hi) from None
        return out[:ny], out[ny:].reshape(nd, ny, -1)

    def predict(self, start, derivs=None) -> float:
        """Tangent step from a previous result: sum_k d(.)/dp_k (p_k - p_k,prev)."""
        derivs = start.sensitivities if derivs is None else derivs
        return sum(s * (self.values[k] - start.params[k]) for k, s in derivs.items() if math.isfinite(s))

    # -- static value and its derivatives -----------------------------------------------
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
        # resolve it (case 4 with m = 1e30: da/dM = 1e-16 is round-off; it was raised as
        # NotImplementedError)
        if abs(a1[0]) > 1e-9 * (abs(a0[0]) + abs(ap[self.K.iM] * Ms) + 1.0):
            raise InfeasibleError("M", "the torque that balances gravity at the start cannot be resolved "
                                  "in double precision for these parameter values")
        return Ms, -ap1[: self.K.np] / ap1[self.K.iM]  # dM_s/dp at M_s

    # -- x-domain -------------------------------------------------------------------------
    def pieces(self):
        """[(x_a, x_b, mode, dx_a/dp, dx_b/dp)] covering [x0, l], split at the mode guard."""
        zero = np.zeros(self.K.np)
        if self.K.guard is None:
            return [(self.x0, self.l, 0, zero, zero)]
        g = lambda x: float(self.K.guard(x, self.p(0.0))[0])
        xs = np.linspace(self.x0, self.l, 257)
        gs = np.array(self.K.mapped("guard", xs.size)(xs[None, :], self.p(0.0))[0]).ravel()
        roots = [_bisect(g, xs[i], xs[i + 1], 1e-14) for i in range(len(xs) - 1) if gs[i] * gs[i + 1] < 0]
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

    def survey_x(self, M):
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

    def chain_x(self, M, X, full=False):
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

    def newton_x(self, M, X, xa=None, xb=None, maxiter: int = 60):
        """Newton on (M, x*) for [w(x*), dw/dx(x*)] = 0, x* kept in the bracket (xa, xb).

        Returns M*, x*, |w| at the last evaluation and the last step in M.
        """
        xa, xb = self.x0 if xa is None else xa, self.l if xb is None else xb
        for _ in range(maxiter):
            w, wM, mode = self.chain_x(M, X)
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

    def solve_x(self, start=None):
        """Static or x-domain threshold: survey at M_s, then Newton on the touching point."""
        Ms, dMs = self.static(self.parts[0][2])
        for a, b, mode, _, _ in self.parts:  # the x-domain form needs a = A(x) + B(x) v^2
            for x in np.linspace(a, b, 4)[1:-1]:
                for v in (0.3, 1.7):
                    res = float(self.K.affine_residual(x, v, self.p(Ms, mode)))
                    if abs(res) > 1e-8 * (1 + abs(Ms)):
                        raise NotImplementedError(f"{self.K.model.name}: a is not affine in v^2")
        if start is not None and start.method == "x-domain":  # continuation: Newton first
            try:
                X = start.touching["x"] + self.predict(start, start.touching_sensitivities)
                # a few steps: a neighbour that has turned static is better found by the survey
                M, X, res, step = self.newton_x(start.threshold + self.predict(start), X, maxiter=8)
                if M > Ms * (1 + 1e-9):
                    return self._settle_x(M, X, res, step)
            except (IntegrationError, np.linalg.LinAlgError):
                pass
        xs, w, wM = self.survey_x(Ms)
        Mc = _crossing_torques(Ms, w, wM)
        k = int(np.argmax(Mc))
        if Mc[k] <= Ms * (1 + 1e-9):
            near = self._dip_at_start(Ms, xs[1] - self.x0)
            if near is None:
                self.history.append(Ms)
                return dict(M=Ms, sens=dMs, method="static", x=self.x0, t=0.0, residual=0.0, err=0.0,
                            check=(xs, w, wM, Ms))
            xs, Mc, k = near
        if Mc[k] > self.max_torque:
            raise InfeasibleError("M", f"the threshold exceeds the search range "
                                  f"(> {self.max_torque:g} N m){WIDER}")
        bracket = (xs[k - 2] if k >= 2 else self.x0, xs[k + 2] if k + 2 < xs.size else self.l)
        return self._settle_x(*self.newton_x(Mc[k], xs[k], *bracket))

    def _dip_at_start(self, Ms, width, zooms: int = 4):
        """(x, Mc, k) of a survey close to x0 that sees w dip below zero at M = Ms, or None.

        At Ms the start is an equilibrium (a = 0, so w = w' = 0 at x0); if the gravity torque
        still grows there (w'' = df/dx < 0), w turns negative at once and the threshold lies
        above Ms, with a touching point so close to x0 that the survey grid can step over it
        (case 3 just above the critical gr = 2 pi r0^2 / l: the dip is ~0.03 m long at
        gr = 0.01968, where the threshold is 6.6e-7 above Ms).  Surveys of [x0, x0 + width],
        shrunk by the grid size each time, find it.
        """
        a, b, mode, _, _ = self.parts[0]
        _, fx, _, fp = (np.array(v, dtype=float).ravel() for v in self.K.fq(self.x0, 0.0, self.p(Ms, mode)))
        # round-off of a flat gravity torque (case 2 with the rope end on the ground: fx ~ -1e-14)
        # is no dip: compare with the change of w'' across the whole rope that M itself makes
        if not fx[0] < -1e-9 * abs(fp[self.K.iM]) * Ms / (b - a):
            return None
        for _ in range(zooms):
            width = min(width, b - a)
            Y, S = self.integrate("survey", "grid", [0.0], Ms, mode, a, a + width)
            xs = a + width * np.linspace(0, 1, self.K.n)[1:]
            Mc = _crossing_torques(Ms, Y[0], S[1, 0])  # w(x0) = 0 for every M
            k = int(np.argmax(Mc))
            if Mc[k] > Ms * (1 + 1e-12):  # (round-off of w near x0 is ~1e-14 Ms)
                return xs, Mc, k
            width = xs[1] - a
        return None

    def _settle_x(self, M, X, res, step):
        """Check that x* is the global minimum of w (else restart there); sensitivities."""
        for _ in range(4):
            if M > self.max_torque:
                raise InfeasibleError("M", f"the threshold exceeds the search range "
                                      f"(> {self.max_torque:g} N m){WIDER}")
            xs, w, wM = self.survey_x(M)
            Mc = _crossing_torques(M, w, wM)
            k = int(np.argmax(Mc))
            if Mc[k] <= M * (1 + 1e-9):
                break
            bracket = (xs[k - 2] if k >= 2 else self.x0, xs[k + 2] if k + 2 < xs.size else self.l)
            M, X, res, step = self.newton_x(Mc[k], xs[k], *bracket)
        else:
            raise ConvergenceError("threshold: the touching point did not settle", math.nan)
        G, dG, mode = self.chain_x(M, X, full=True)
        # implicit function theorem on [w(x*), w'(x*)] = 0: d(M*, x*)/dp; dM*/dp = -G_p/G_M
        f, fx, fw, fp = (np.array(v, dtype=float).ravel() for v in self.K.fq(X, G, self.p(M, mode)))
        F2p = fw[0] * dG + fp[: self.K.np]
        J = np.array([[dG[self.K.iM], f[0]], [F2p[self.K.iM], fx[0] + fw[0] * f[0]]])
        dMX = -np.linalg.solve(J, np.vstack([dG, F2p]))
        return dict(M=M, sens=-dG / dG[self.K.iM], dx=dMX[1], method="x-domain", x=X, t=None,
                    residual=max(res, abs(G)), err=step, check=(xs, w, wM, M))

    # -- time domain -----------------------------------------------------------------------
    def survey_t(self, M, T):
        """t, x, v and dv/dM on the grid over [0, T] at torque M (one call)."""
        Y, S = self.integrate("survey", "grid", [self.x0, self.values["v0"]], M, 0, 0.0, T)
        return T * np.linspace(0, 1, self.K.n)[1:], Y[0], Y[1], S[0, 1]

    def newton_t(self, M, T, tol=1e-12):
        """Newton on G(M) = v(T; M), safeguarded by the bracket of signs seen so far.

        Stops when the step is below ``tol`` M, or below 1e-9 M and no longer shrinking
        (the integration noise of v(T) amplified by the unstable mode sets the floor).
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

    def solve_t(self, start=None):
        """Newton on v(T; M) = 0, continued in the horizon T until the roots have converged.

        T starts at 23/lambda (lambda: growth rate of the unstable mode at the start), so that
        exp(-lambda T) ~ 1e-10; it is raised (by at most 1.5x per step, so that the trajectory
        of the previous root stays near the model's domain) until the extrapolated change of
        the root is below htol M* and lambda T >= 20 also for the sensitivities.
        """
        Ms, _ = self.static(0)
        T = self.first_horizon(Ms)
        if start is not None and start.method == "time-domain":  # continuation
            Ts, M = start.horizon, start.threshold + self.predict(start)
        else:
            Ts, M = T, 2.0 * Ms
            for attempt in range(6):  # far from M* the state may run out of the model's domain
                try:
                    t, x, v, vM = self.survey_t(M, Ts)
                    break
                except IntegrationError:
                    if attempt == 5:
                        raise
                    Ts *= 0.5
            M = M - v[-1] / vM[-1] if vM[-1] > 0 else M
        i1, i2 = -1 - (self.K.n - 1) // 8, -1 - (self.K.n - 1) // 4
        for _ in range(30):
            if not Ms <= M <= self.max_torque:
                raise InfeasibleError("M", f"no threshold in [{Ms:g}, {self.max_torque:g}] N m{WIDER}")
            M, res, step = self.newton_t(M, Ts, 1e-12 if Ts >= T else 1e-9)
            if Ts < T:
                Ts = min(T, 1.5 * Ts)
                continue
            t, x, v, vM = self.survey_t(M, T)  # roots for shorter horizons: M - v(t)/v_M(t)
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
        return dict(M=M, sens=-dG / dG[self.K.iM], method="time-domain", x=float(x[-1]), t=None,
                    residual=res, err=err + step, T=T, check=(t, x, v, M))

    # -- checks on the threshold trajectory -----------------------------------------------
    def modes(self, x):
        """Mode index at each x (the piece containing it)."""
        ends = np.array([pc[1] for pc in self.parts])
        idx = np.minimum(np.searchsorted(ends, x, side="left"), len(ends) - 1)
        return np.array([pc[2] for pc in self.parts])[idx]

    def evaluate(self, name, x, M, *args):
        """A kernel function at many points at once (mapped), p per point with its mode."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        P = np.tile(self.p(M)[:, None], (1, x.size))
        P[-1] = self.modes(x)
        return np.array(self.K.mapped(name, x.size)(*args, x[None, :], P)).ravel()

    def slack_check(self, out):
        """InfeasibleError if the tension S turns negative on the threshold trajectory."""
        if out["method"] == "time-domain":
            t, x, v, M = out["check"]
        else:
            x, w, _, M = out["check"]
            keep = x <= out["x"] if out["method"] == "x-domain" else slice(None)
            x, v = x[keep], np.sqrt(np.maximum(w[keep], 0.0))
            t = np.zeros_like(x)
        taut = self.evaluate("taut", x, M, t[None, :], v[None, :]) if x.size else x
        if taut.size and taut.min() < 0:
            j = int(np.argmin(taut))
            raise InfeasibleError("M", f"the rope goes slack (S < 0) at x = {x[j]:.6g} m on the threshold "
                                  f"trajectory (M = {M:.10g} N m): the rigid-rope model is invalid there")

    def first_horizon(self, Ms) -> float:
        """23 / lambda (s), lambda the growth rate of the unstable mode at rest at x0 under the
        static torque: exp(-lambda T) ~ 1e-10 (time domain)."""
        A = np.array(self.K.linear(0.0, [self.x0, 0.0], self.p(Ms)))
        if not np.all(np.isfinite(A)):  # alpha = 1e200: numpy's eigvals raised LinAlgError
            raise InfeasibleError("M", "the dynamics at the start overflow double precision for these "
                                  "parameter values")
        lam = max(np.linalg.eigvals(A).real)
        return 23.0 / lam if lam > 0 else 2.0 * self.K.model.t_end

    def torque_scale(self, static_max: float) -> float:
        """A torque of the threshold's order, to size the default search range: the static
        maximum of the gravity torque at t = 0 and, where the model depends on time (case 4:
        the radius grows), the gravity torque at x0 at the end of the first horizon.  (At
        t = 0 alone, case 4 with alpha = 50 had the range [19.6, 1962] N m for M* = 2765.)"""
        if self.K.kind != "time":
            return static_max
        t = self.first_horizon(self.static(0)[0])
        return max(static_max, float(self.K.gravity_torque_at(t, self.x0, self.p(0.0))))

    def static_max(self):
        """max over x in [x0, l] of the gravity torque ms g r at rest (t = 0), N m."""
        xs = np.linspace(self.x0, self.l, 401)
        vals = self.evaluate("gravity_torque", xs, 0.0)
        k = int(np.argmax(vals))
        if k in (0, len(xs) - 1):
            return float(vals[k])
        best = _golden_max(lambda x: float(self.evaluate("gravity_torque", x, 0.0)[0]),
                           xs[k - 1], xs[k + 1], 1e-10)
        return max(vals[k], best)


def _crossing_torques(M, w, wM) -> np.ndarray:
    """Per survey point, the torque at which w (affine in M) would touch zero there:
    M - w / w_M where w grows with M, -inf elsewhere."""
    return np.where(wM > 0, M - w / np.where(wM > 0, wM, 1.0), -np.inf)


def _resolvable(a: float, b: float, xtol: float) -> bool:
    """Is [a, b] still wider than ``xtol`` and than the spacing of doubles there?  (A fixed
    xtol of 1e-10 m never came within reach at x ~ 1e28: case 3 with l = 1e30 looped.)"""
    return b - a > max(xtol, 4 * np.finfo(float).eps * max(abs(a), abs(b)))


def _bisect(f, a: float, b: float, xtol: float) -> float:
    """Root of f on [a, b] (a sign change) by bisection."""
    fa = f(a)
    while _resolvable(a, b, xtol):
        c = 0.5 * (a + b)
        fc = f(c)
        if fc == 0:
            return c
        if (fc < 0) == (fa < 0):
            a, fa = c, fc
        else:
            b = c
    return 0.5 * (a + b)


def _golden_max(f, a: float, b: float, xtol: float) -> float:
    """Largest value of a unimodal f on [a, b] by golden-section search."""
    q = (math.sqrt(5) - 1) / 2
    c, d = b - q * (b - a), a + q * (b - a)
    fc, fd = f(c), f(d)
    while _resolvable(a, b, xtol):
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - q * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + q * (b - a)
            fd = f(d)
    return max(fc, fd)
