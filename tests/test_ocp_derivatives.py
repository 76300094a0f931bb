"""The assembled Jacobian and Hessian of the collocation NLP equal CasADi's own."""
import casadi as ca
import numpy as np
import pytest

from winchocp.ocp.transcription import Transcription
from winchocp.ocp.parts import Arc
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
