"""Energy balance of case 1 (the only case whose mechanical energy the package reports).

Correct equation (docs/model.md): the whole rope + drum is a constant-mass system, so the work
of the torque W = int M omega dt equals the change of kinetic + potential energy,
K = (Mb/2 + m) v^2/2, P = -rho g (l - x)^2/2.  With omega = v/r and constant M, W = M x/r
exactly.  The mistaken equation (differentiate_inertia = true) adds the drag torque
(dJ/dt) omega = (m/l) r v^2, whose power (m/l) r v^2 omega = rho v^3 is lost:
W - dE = int_0^t rho v^3 dt, increasing while v > 0, so energy_balance_error (max over t of
|W - dE|) is that integral at the end of the run (740.86 J for the paper's data).
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad, simpson

import reference as R
from winchocp import simulate

METHODS = ("idas", "cvodes")
G = 9.81


@pytest.mark.parametrize("method", METHODS)
def test_case1_energy_balance(method):
    tr = simulate("ex1", method=method)
    W = tr.extra["work"]
    assert tr.status == "fully_wound"
    assert W[-1] == pytest.approx(49.25 * 20 / 0.25, rel=1e-8)  # M l / r = 3940 J
    # energy_balance_error tiny relative to the work: < 1e-7 relative at rtol 1e-10; in fact
    # round-off of the 3940 J: below 7e-12 J with CVODES, 7e-11 J with IDAS (6.8e-12, 6.8e-11)
    assert tr.energy_balance_error < 1e-7 * W[-1]
    assert tr.energy_balance_error < {"cvodes": 7e-12, "idas": 7e-11}[method]
    # it is what it says: max |W - (E - E0)| from the reported terms
    E = tr.extra["kinetic"] + tr.extra["potential"]
    assert tr.energy_balance_error == pytest.approx(np.max(np.abs(W - (E - E[0]))), rel=1e-12, abs=1e-12)
    # the reported energy terms are the hand-written ones at the trajectory's states
    K, P = R.Case("ex1").energy(tr.x, tr.v)
    np.testing.assert_allclose(tr.extra["kinetic"], K, rtol=1e-13, atol=1e-10)
    np.testing.assert_allclose(tr.extra["potential"], P, rtol=1e-13, atol=1e-10)
    # work is the quadrature of M omega: M x / r pointwise (solver quadrature tolerance)
    np.testing.assert_allclose(W, 49.25 * tr.x / 0.25, rtol=0, atol=1e-7 * W[-1])


@pytest.mark.parametrize("method", METHODS)
def test_mistaken_inertia_loses_int_rho_v3(method):
    params = {"differentiate_inertia": True}
    tr = simulate("ex1", params, method=method)
    ref = R.cached("ex1", params)
    rho = 1.0  # m/l = 20/20
    lost, _ = quad(lambda t: rho * ref.v(t)[0] ** 3, 0, ref.t_final, epsabs=1e-10, epsrel=1e-13, limit=500)
    assert lost == pytest.approx(740.862, abs=1e-3)
    assert tr.energy_balance_error > 100.0
    # package vs reference integral: both W and E carry ~rtol-relative errors (W = 3940 J)
    assert tr.energy_balance_error == pytest.approx(lost, rel=1e-7)
    # pointwise: W - dE (t) = int_0^t rho v^3 of the reference, on the run's grid
    W = tr.extra["work"]
    E = tr.extra["kinetic"] + tr.extra["potential"]
    cum = np.concatenate([[0.0], np.cumsum([quad(lambda t: rho * ref.v(t)[0] ** 3, a, b, epsabs=1e-12)[0]
                                            for a, b in zip(tr.t[:-1], tr.t[1:])])])
    np.testing.assert_allclose(W - (E - E[0]), cum, rtol=0, atol=1e-7 * lost)


@pytest.mark.parametrize("method", METHODS)
def test_mistaken_inertia_loss_from_the_runs_own_speed(method):
    """Simpson's rule on the run's own v at 4000 output points (h = 2.6 ms): its error
    (~h^4, measured 4e-5 J at h = 26 ms) is far below the 1e-8 relative asked here."""
    tr = simulate("ex1", {"differentiate_inertia": True}, method=method, n_points=4000)
    lost = simpson(tr.v**3, x=tr.t)
    assert tr.energy_balance_error == pytest.approx(lost, rel=1e-8)


@pytest.mark.parametrize("method", METHODS)
def test_energy_balance_with_torque_schedule(method):
    """Piecewise torque, including a phase below the static torque (the drum stops and
    reverses):
    W = sum M_i (x(t_i+1) - x(t_i)) / r and the balance still holds."""
    breaks, values = [0.0, 3.0, 6.0, 12.0], [52.0, 30.0, 55.0]  # stalls at ~5 s, winds at 10.3 s
    tr = simulate("ex1", method=method, torque=(breaks, values))
    W = tr.extra["work"]
    for b in breaks[1:-1]:  # breaks are output points, so np.interp is exact there
        assert np.min(np.abs(tr.t - b)) < 1e-12
    end = min(tr.t[-1], breaks[-1])
    seg = [(breaks[i], min(breaks[i + 1], end), values[i]) for i in range(3) if breaks[i] < end]
    expected = sum(M * (np.interp(b, tr.t, tr.x) - np.interp(a, tr.t, tr.x)) / 0.25 for a, b, M in seg)
    assert W[-1] == pytest.approx(expected, rel=1e-8)
    assert [e.name for e in tr.events] == ["stalled", "fully_wound"]
    assert tr.energy_balance_error < 1e-7 * np.max(np.abs(W))


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(l=st.floats(5.0, 50.0), m=st.floats(1.0, 50.0), Mb=st.floats(1.0, 50.0),
       r=st.floats(0.05, 1.0), excess=st.floats(0.01, 1.0), method=st.sampled_from(METHODS))
def test_energy_balance_holds_for_random_parameters(l, m, Mb, r, excess, method):
    """Any valid case-1 data with M above the static torque m g r, from rest at x0 = 0:
    the balance holds (1e-7 relative to the work) and x(t) is the cosh closed form."""
    M = m * G * r * (1 + excess)
    p = dict(l=l, m=m, Mb=Mb, r=r, M=M)
    T = R.case1_wound_time(**p)
    tr = simulate("ex1", p, method=method, t_end=1.2 * T)
    assert tr.status == "fully_wound"
    W = tr.extra["work"]
    assert W[-1] == pytest.approx(M * l / r, rel=1e-7)
    assert tr.energy_balance_error < 1e-7 * W[-1]
    # closed form; the tolerance is the one of test_simulate (300 rtol l, see there)
    tol_x = 300 * 1e-10 * l
    np.testing.assert_allclose(tr.x, R.case1_x(tr.t, **p), rtol=0, atol=tol_x)
    assert abs(tr.t[-1] - T) <= tol_x / R.case1_v(T, **p)
