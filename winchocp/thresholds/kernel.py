"""CasADi functions and integrators of the threshold computation (:mod:`winchocp.thresholds`).

One :class:`Kernel` per (case, option set, tolerances, survey grid) holds the explicit
acceleration, the guard and torque functions and the CVODES integrators, with the
variational equations for the sensitivities, all built once from the case's DAE.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..caching import BoundedCache
from ..models import get_model
from ..numerics import CVODES, integrator

GRID = 401  #: output points of a survey run
_KERNELS = BoundedCache("threshold kernels", 32)


class Kernel:
    """CasADi functions and integrators of one (model, options, tolerances); built once.

    The independent variable s in [0, 1] maps to xi = lo + s (hi - lo) (xi = x in the
    x-domain, t in the time domain); ``lo``, ``hi`` are appended to the DAE parameters, so
    endpoints, torque and all physical values are CasADi parameters of cached integrators.
    """

    def __init__(self, model, options: dict, rtol: float, atol: float, n: int):
        dae = model.dae(options)
        self.model, self.dae, self.n = model, dae, n
        self.names = dae.p_names[:-1]
        self.iM, self.np = self.names.index("M"), len(self.names)
        t, (xs, vs), p = dae.t, ca.vertsplit(dae.x), dae.p
        acc = dae.ode_explicit[1]
        self.kind = "time" if ca.depends_on(acc, t) else "x"
        s, lo, hi = ca.SX.sym("s"), ca.SX.sym("lo"), ca.SX.sym("hi")
        xi, P = lo + s * (hi - lo), ca.vertcat(p, lo, hi)
        self.nP = P.numel()
        rest = ca.substitute(ca.substitute(acc, t, 0.0), vs, 0.0)
        self.rest = ca.Function("rest", [xs, p], [rest, ca.jacobian(rest, p)])
        tg = ca.substitute(dae.outputs["ms"] * p[self.names.index("g")] * dae.outputs["r"],
                           ca.vertcat(t, vs), ca.vertcat(0.0, 0.0))
        self.gravity_torque = ca.Function("tg", [xs, p], [tg])  # N m, at rest at t = 0
        tg_t = ca.substitute(dae.outputs["ms"] * p[self.names.index("g")] * dae.outputs["r"], vs, 0.0)
        self.gravity_torque_at = ca.Function("tg_t", [t, xs, p], [tg_t])  # N m, at rest at time t
        taut = ca.substitute(dae.outputs["taut"], dae.S, dae.S_explicit)
        self.taut = ca.Function("taut", [t, vs, xs, p], [taut])
        self._maps = {}
        self.guard = None
        if dae.mode_guard is not None:
            if self.kind == "time":
                raise NotImplementedError(f"{model.name}: multi-mode non-autonomous model")
            gd = ca.substitute(ca.substitute(dae.guard_function(t, dae.x, dae.S, p), t, 0), vs, 0)
            self.guard = ca.Function("guard", [xs, p], [gd, ca.jacobian(gd, xs), ca.jacobian(gd, p)])
        if self.kind == "x":  # w = v^2, a = A(x) + B(x) v^2
            a0 = ca.substitute(acc, t, 0.0)
            A = ca.substitute(a0, vs, 0.0)
            B = ca.substitute(a0, vs, 1.0) - A
            w = ca.SX.sym("w")
            f = 2 * (A + B * w)  # dw/dx, m/s^2
            self.fq = ca.Function("fq", [xs, w, p], [f, ca.jacobian(f, xs), ca.jacobian(f, w),
                                                     ca.jacobian(f, p)])
            self.affine_residual = ca.Function("aff", [xs, vs, p], [a0 - A - B * vs**2])
            y, rate = w, ca.substitute(f, xs, xi)
            self.dirs = {"survey": ([0], [self.iM]), "full": ([0], list(range(self.np)) + [self.nP - 2, self.nP - 1])}
        else:
            y, rate = dae.x, ca.substitute(ca.vertcat(vs, acc), t, xi)
            self.linear = ca.Function("lin", [t, dae.x, p], [ca.jacobian(ca.vertcat(vs, acc), dae.x)])
            self.dirs = {"survey": ([], [self.iM]), "full": ([], list(range(self.np)))}
        self.ny = y.numel()
        self.spec = {"t": s, "x": y, "p": P, "ode": (hi - lo) * rate}  # the plain system in s
        self.integrators = {}
        for key, (dy, dp) in self.dirs.items():
            state, ode, seed = self._variational((hi - lo) * rate, y, P, dy, dp)
            spec = {"t": s, "x": state, "p": P, "ode": ode}
            for g, outputs in {"grid": n - 1, "end": 1}.items():  # s = 1/(n-1), ..., 1; s = 1 only
                if key == "full" and g == "grid":
                    continue
                # max_num_steps is per output interval: ~25x the work of a run in the x-domain.
                # Not more there: a survey's first interval next to a tiny radius (case 3 with
                # r0 = 1e-4 m, where r' = gr / (2 pi r) is steep) would need thousands, but with
                # 1000 a case-3 rope of 1e6 m runs for minutes instead of failing at once.  The
                # time domain (case 4) needs thousands where the radius is tiny or grows fast
                # (r0 = 1e-4 m, alpha = 50, g = 1e-6 fails at 200)
                steps = 50000 if g == "end" else (200 if self.kind == "x" else 5000)
                f = integrator(f"thr_{model.name}_{key}_{g}", CVODES(), spec, outputs, rtol, atol,
                               key=id(dae), owner=dae, max_num_steps=steps)
                self.integrators[key, g] = (f, seed, len(dy) + len(dp))

    def mapped(self, name: str, n: int) -> ca.Function:
        if (name, n) not in self._maps:
            self._maps[name, n] = getattr(self, name).map(n)
        return self._maps[name, n]

    @staticmethod
    def _variational(rhs, y, P, dy, dp):
        """State [y; vec(Y)] with Y = dy/dtheta for theta = (y0[dy], P[dp]); Y(0) = seed."""
        ny, nd = y.numel(), len(dy) + len(dp)
        Y = ca.SX.sym("Y", ny, nd)
        EP, seed = ca.DM.zeros(P.numel(), nd), np.zeros((ny, nd))
        for c, i in enumerate(dy):
            seed[i, c] = 1.0
        for c, j in enumerate(dp):
            EP[j, len(dy) + c] = 1.0
        dY = ca.mtimes(ca.jacobian(rhs, y), Y) + ca.mtimes(ca.jacobian(rhs, P), EP)
        return ca.vertcat(y, ca.vec(Y)), ca.vertcat(rhs, ca.vec(dY)), seed.reshape(-1, order="F")


def kernel(case, options=None, rtol=1e-11, atol=1e-13, n=GRID) -> Kernel:
    """The cached :class:`Kernel` of a case, option set, tolerances and survey grid size."""
    model = get_model(case)
    key = (model.name, model.option_key(options), rtol, atol, n)
    found = _KERNELS.get(key)
    if found is None:
        found = _KERNELS.put(key, Kernel(model, dict(model.option_key(options)), rtol, atol, n))
    return found
