"""Case 2 against first principles: the discrete chain of ``winchocp.validation``.

The chain (N point masses, lifted with momentum-conserving inelastic jerks, laid down with
no impulse on the chain, exact between its events) is compared with the continuum model
simulated at ``rtol=1e-12``.  Why the orders are what they are:

- Winding, both the chain and the continuum conserve the law ``d(mu v)/dt = F`` (``mu`` the
  generalized moving mass, ``F = M/r - rho h g`` constant), the chain between its jerks and
  through them.  So ``int mu dx = p0 t + F t^2/2`` in both, and the chain's ``mu``, the
  continuum's ``Mb/2 + rho (h + x)`` rounded to the nearest link centre, has the same
  integral over every link cell: at whole numbers of links (``ground_cleared`` among them)
  the chain's times are the continuum's to round-off, and at ``x = k d + xi`` the chain
  lags by ``rho xi^2 / (2 mu)`` in position, second order.
- Paying out, ``flux=pickup`` is ``mu(x) a = F`` and the chain its piecewise-constant
  ``mu``: ``v^2/2`` is ``F int dx/mu``, a midpoint rule, second order.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import winchocp
from winchocp.errors import ParameterError
from winchocp.validation import chain_run

NS = (100, 200, 400, 800, 1600, 6400)
#: a wound length at a third of a link from the nearest link centre for every N in NS
#: (N d = 80 m, x/d = 24 1/3, 48 2/3, ...)
X_WIND = 0.8 * (24 + 1 / 3)
PAY = {"M": 30.0, "x0": 40.0, "v0": -1.0}  # below the holding torque m h g r / l = 49 N m


def _simulate(params, flux, **kw):
    return winchocp.simulate("ex2", {**params, "flux": flux}, rtol=1e-12, atol=1e-14, **kw)


def _slope(ns, errors):
    return np.polyfit(np.log(ns), np.log(np.abs(errors)), 1)[0]


@pytest.fixture(scope="module")
def winding():
    """Position errors (m) of the chain at X_WIND: x_continuum(T_chain) - X_WIND."""
    out = []
    for N in NS:
        T = chain_run(None, N).time_at(X_WIND)
        out.append(_simulate({}, "pickup", t_end=T).x[-1] - X_WIND)
    return np.array(out)


@pytest.fixture(scope="module")
def paying_out():
    """Times (s) to unwind the rope: the chain's for each N, and the continuum's."""
    chain = np.array([chain_run(PAY, N).t_final for N in NS])
    ref = {flux: _simulate(PAY, flux) for flux in ("pickup", "paper")}
    assert all(r.status == "rope_unwound" for r in ref.values())
    return chain, {flux: r.t_final for flux, r in ref.items()}


@pytest.mark.parametrize("params", [None, PAY, {"M": 30.0, "x0": 20.0, "v0": 3.0}, {"M": 80.0, "v0": 1.0}])
@pytest.mark.parametrize("N", [100, 1600])
def test_energy_balance_closes_to_round_off(params, N):
    run = chain_run(params, N)
    terms = (run.work, run.kinetic, run.potential, run.pickup_loss, run.laid_down)
    assert abs(run.energy_balance_error) <= 1e-12 * max(abs(t) for t in terms) * math.sqrt(len(run.t))
    assert run.pickup_loss >= 0 and run.laid_down >= 0


def test_a_reversal_picks_up_and_lays_down():
    run = chain_run({"M": 30.0, "x0": 20.0, "v0": 3.0}, 400)
    assert {"pickup", "landing"} <= set(run.kind) and run.status == "rope_unwound"
    assert run.pickup_loss > 0 and run.laid_down > 0
    assert run.x[0] == 20.0 and run.x[-1] == 0.0


def test_time_and_position_are_inverse():
    run = chain_run(None, 200)
    for x in (0.1, 7.3, 19.4, 59.9):
        assert run.position_at(run.time_at(x)) == pytest.approx(x, abs=1e-12)
    assert run.time_at(61.0) is None


def test_winding_is_exact_at_whole_links():
    """ground_cleared (x = l - h, a whole number of links): the chain's time is the
    continuum's to the tolerance of the integration, whatever N; paper = pickup here."""
    refs = [_simulate({}, flux).event("ground_cleared").t for flux in ("pickup", "paper")]
    assert refs[0] == pytest.approx(refs[1], abs=1e-9)
    for N in (100, 400, 1600):
        run = chain_run(None, N)
        assert run.status == "ground_cleared"
        assert run.t_final == pytest.approx(refs[0], abs=1e-9)


def test_winding_converges_at_second_order(winding):
    """Measured: slope -2.000; error * N^2 = -7.996 m, the predicted rho xi^2/(2 mu)."""
    assert _slope(NS, winding) == pytest.approx(-2.0, abs=0.01)
    mu = 10 / 2 + 1.0 * (20.0 + X_WIND)  # kg: Mb/2 + rho (h + x)
    for N, error in zip(NS, winding):
        xi = 80.0 / N / 3
        assert error == pytest.approx(-xi**2 / (2 * mu), rel=2e-3)


def test_paying_out_converges_to_pickup_not_paper(paying_out):
    """Measured: slope -1.985 against pickup (error * N^2 -> 2.97 s); paper 0.991 s off."""
    chain, ref = paying_out
    errors = chain - ref["pickup"]
    assert _slope(NS, errors) == pytest.approx(-2.0, abs=0.05)
    assert np.all(np.abs(errors) < 3.0 / np.array(NS) ** 2)
    off = chain - ref["paper"]
    assert np.all(np.abs(off + 0.991) < 0.002)  # the paper's braking flux: ~1 s slower
    assert np.all(np.abs(off) > 1e3 * np.abs(errors))


@pytest.mark.parametrize("params, N, name", [
    (None, 2.0, "N"), (None, 0, "N"), ({"x0": 0.3}, 100, "x0"), ({"h": 20.3}, 100, "h"),
    ({"x0": 70.0}, 100, "x0"), ({"hh": 1.0}, 100, "hh")])
def test_bad_input_is_refused_by_name(params, N, name):
    with pytest.raises(ParameterError) as info:
        chain_run(params, N)
    assert info.value.name == name
