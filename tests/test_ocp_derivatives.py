"""The assembled Jacobian and Hessian of the collocation NLP equal CasADi's own; the Radau
IIA nodes, derivative matrix and weights equal an exact construction."""
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

from winchocp.ocp.transcription import Transcription
from winchocp.ocp.parts import Arc, radau
from winchocp.models import get_model


@pytest.mark.parametrize("case, objective, arcs, rate", [
    ("ex1", "time", [Arc(0, 4, "upper"), Arc(0, 3, "taut")], False),
    ("ex2", "effort", [Arc(0, 3, "free"), Arc(1, 4, "linear")], False),
    ("ex3", "peak", [Arc(0, 3, "free"), Arc(0, 2, "speed"), Arc(0, 3, "lower")], False),
    ("ex4", "effort", [Arc(0, 5, "free")], True),
])
def test_assembled_derivatives_match_casadi(case, objective, arcs, rate):
    key = get_model(case).option_key({})
    tr = Transcription(case, key, objective, arcs, 3, rate)
    nlp = tr._nlp
    w, p = nlp["x"], nlp["p"]
    lam_f, lam_g = ca.MX.sym("lf"), ca.MX.sym("lg", tr.ng)
    ref_J = ca.Function("J", [w, p], [ca.jacobian(nlp["g"], w)])
    ref_H = ca.Function("H", [w, p, lam_f, lam_g],
                        [ca.triu(ca.hessian(lam_f * nlp["f"] + ca.dot(lam_g, nlp["g"]), w)[0])])
    jac_g, hess = tr._solver_opts["jac_g"], tr._solver_opts["hess_lag"]
    rng = np.random.default_rng(1)
    for _ in range(2):
        wv = rng.uniform(0.5, 2.0, tr.nw)
        pv = rng.uniform(0.5, 2.0, tr.np)
        lf, lg = rng.standard_normal(), rng.standard_normal(tr.ng)
        g, J = jac_g(wv, pv)
        g_ref = ca.Function("g", [w, p], [nlp["g"]])(wv, pv)
        np.testing.assert_allclose(np.asarray(g).ravel(), np.asarray(g_ref).ravel(), rtol=1e-12, atol=1e-12)
        Jr = ref_J(wv, pv)
        scale = max(1.0, float(ca.norm_inf(Jr)))
        assert float(ca.norm_inf(ca.densify(J) - ca.densify(Jr))) <= 1e-10 * scale
        H, Hr = hess(wv, pv, lf, lg), ref_H(wv, pv, lf, lg)
        scale = max(1.0, float(ca.norm_inf(Hr)))
        assert float(ca.norm_inf(ca.densify(H) - ca.densify(Hr))) <= 1e-10 * scale


def _exact_lagrange(tau):
    """The derivative of each Lagrange polynomial of the nodes ``tau`` at tau[1:], and its
    integral over [0, 1] (for tau[1:]), in exact rational arithmetic from the double nodes."""
    t = [Fraction(x) for x in tau]
    n = len(t)
    C, B = np.zeros((n, n - 1)), np.zeros(n - 1)
    for i in range(n):
        coeff = [Fraction(1)]                    # ascending powers of L_i
        for k in range(n):
            if k != i:
                new = [Fraction(0)] * (len(coeff) + 1)
                for q, c in enumerate(coeff):
                    new[q + 1] += c / (t[i] - t[k])
                    new[q] -= t[k] * c / (t[i] - t[k])
                coeff = new
        for j in range(1, n):
            C[i, j - 1] = float(sum(q * c * t[j] ** (q - 1) for q, c in enumerate(coeff) if q))
        if i:
            B[i - 1] = float(sum(c / (q + 1) for q, c in enumerate(coeff)))
    return C, B


@pytest.mark.parametrize("degree", range(1, 10))
def test_radau_matrices(degree):
    """Nodes: 0 and the roots of P_d(2s - 1) - P_(d-1)(2s - 1) (Legendre polynomials), the
    last one 1; C and B as the Lagrange polynomials of those nodes give them (to the
    round-off of either construction, which grows with the degree).  B is the Radau IIA
    quadrature rule on the d collocation points: the integrals of their own Lagrange
    polynomials, which sum to 1 (at d = 1 the implicit Euler weight 1; from d = 2 on the
    same as integrating the basis of the d + 1 nodes, whose node 0 then weighs 0)."""
    tau, C, B = radau(degree)
    shifted = np.polynomial.legendre.Legendre.basis(degree) - np.polynomial.legendre.Legendre.basis(degree - 1)
    roots = np.sort((np.real(shifted.roots()) + 1) / 2)
    assert tau[0] == 0.0 and tau[-1] == 1.0
    assert np.allclose(tau[1:], roots, rtol=0, atol=1e-12)
    C_ref, B_ref = _exact_lagrange(tau)
    tol = 1e-13 if degree <= 6 else 1e-11
    assert C.shape == (degree + 1, degree) and np.abs(C - C_ref).max() <= tol * np.abs(C_ref).max()
    rule = _quadrature_weights(tau[1:])
    assert np.abs(B - rule).max() <= tol and abs(B.sum() - 1.0) <= tol
    assert degree == 1 or np.abs(B_ref - rule).max() <= tol  # node 0 weighs 0 from d = 2 on


def _quadrature_weights(points: np.ndarray) -> np.ndarray:
    """Integrals over [0, 1] of the Lagrange polynomials of ``points`` (exact rational
    arithmetic on the floating-point nodes)."""
    from fractions import Fraction

    nodes = [Fraction(p) for p in points]
    out = []
    for i, pi in enumerate(nodes):
        coeff = [Fraction(1)]  # ascending powers
        for k, pk in enumerate(nodes):
            if k != i:
                coeff = [b - pk * a for a, b in zip(coeff + [Fraction(0)], [Fraction(0)] + coeff)]
                coeff = [c / (pi - pk) for c in coeff]
        out.append(float(sum(c / (q + 1) for q, c in enumerate(coeff))))
    return np.array(out)
