"""The consistent variants against the paper's (docs/model.md, "Energy" and "Where the paper's
equations break first principles").

Energy balances: the work of the torque W against the change of kinetic + potential energy
E, with the energies written by hand in ``reference.py`` from docs/model.md.

- case 1 (also with ``wound_gravity``, whose outer turn has the potential
  ``rho g r^2 (1 - cos(x/r + phi_w))``) and case 3 with ``kinematics = exact`` and no bending
  moment (every inertia): W = E(t) - E(0), to round-off;
- case 2: W = dE + L with L the power ``rho |v|^3 / 2`` lost at the ground in the ground phase,
  integrated on the independent reference trajectory (scipy ``quad``);
- the paper's variants do not close: the imbalance is measured and far above round-off.

The runs are at the package's default tolerances (rtol 1e-10), over 100 times tighter than
the 1e-6 relative closure asserted.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

import reference as R
from winchocp import ParameterError, simulate
from winchocp.cli import main

METHODS = ("idas", "cvodes")
CLOSE = 1e-6  #: relative to the largest work of M


def _balance(tr):
    """W - (E - E0) at every output point, from the package's reported terms."""
    E = tr.extra["kinetic"] + tr.extra["potential"]
    return tr.extra["work"] - (E - E[0])


CONSISTENT = [
    ("ex1", {}),
    ("ex1", {"wound_gravity": True, "M": 50.0}),
    ("ex1", {"wound_gravity": True, "M": 50.0, "phi_w": 2.0}),
    ("ex3", {}),
    ("ex3", {"inertia": "paper"}),
    ("ex3", {"inertia": "paper-components"}),
    ("ex3", {"gr": 0.044, "M": 60.0}),
]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case, params", CONSISTENT)
def test_consistent_variants_close_their_energy_balance(case, params, method):
    tr = simulate(case, params, method=method)
    assert tr.status == "fully_wound"
    W = np.abs(tr.extra["work"]).max()
    assert tr.energy_balance_error <= CLOSE * W
    assert tr.energy_balance_error == pytest.approx(np.abs(_balance(tr)).max(), rel=1e-9, abs=1e-9)
    # the reported energy is the hand-written one at the trajectory's states
    K, P = R.Case(case, params).mechanical_energy(tr.x, tr.v)
    np.testing.assert_allclose(tr.extra["kinetic"], K, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(tr.extra["potential"], P, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("case, params", [("ex3", {}), ("ex3", {"inertia": "paper", "bending": True}),
                                          ("ex1", {"wound_gravity": True, "M": 50.0, "phi_w": 2.0})])
def test_new_variants_follow_the_reference(case, params):
    """The exact kinematics and the outer turn's torque against the hand-written equations."""
    tr = simulate(case, params, rtol=1e-12, atol=1e-14)
    ref = R.cached(case, params)
    assert tr.status == ref.status == "fully_wound"
    assert tr.t_final == pytest.approx(ref.t_final, rel=1e-8)
    np.testing.assert_allclose(tr.v, ref.v(tr.t), rtol=0, atol=1e-8 * np.abs(tr.v).max())


def _ground_loss(ref) -> float:
    """The integral of rho |v|^3 / 2 over the ground phase of a reference run (J)."""
    total = 0.0
    for seg in ref.segments:
        if seg.mode == 0 and seg.t1 > seg.t0:
            part, _ = quad(lambda t: float(ref.case.ground_loss_rate(seg.sol(t)[1])), seg.t0, seg.t1,
                           epsabs=1e-12, epsrel=1e-13, limit=500)
            total += part
    return total


#: case 2 runs: winding from the ground (Fig. 5-6), paying out (Fig. 5-6, and from 40 m at -1 m/s)
GROUND_RUNS = [{"M": 60.0, "x0": 0.0}, {"M": 30.0, "x0": 60.0}, {"M": 30.0, "x0": 40.0, "v0": -1.0}]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("run", GROUND_RUNS)
def test_case2_pickup_balances_with_the_ground_loss(run, method):
    params = {**run, "flux": "pickup"}
    tr = simulate("ex2", params, method=method)
    ref = R.cached("ex2", params)
    assert tr.status == ref.status
    W = tr.extra["work"]
    lost = _ground_loss(ref)
    assert lost > 10.0  # J: the loss is real, not round-off
    assert _balance(tr)[-1] - lost == pytest.approx(0.0, abs=CLOSE * np.abs(W).max())
    # the declared power lost is the hand-written one
    mode = tr.mode
    expected = np.where(mode == 0, 0.5 * ref.case.rho * np.abs(tr.v) ** 3, 0.0)
    np.testing.assert_allclose(tr.extra["dissipation"], expected, rtol=1e-13, atol=1e-12)
    K, P = np.empty_like(tr.x), np.empty_like(tr.x)
    for k in (0, 1):
        sel = mode == k
        K[sel], P[sel] = ref.case.mechanical_energy(tr.x[sel], tr.v[sel], k)
    np.testing.assert_allclose(tr.extra["kinetic"] + tr.extra["potential"], K + P, rtol=1e-12, atol=1e-8)


#: measured imbalances of the paper's variants (docs/model.md, "Energy"), J, at the end of the run
PAPER_IMBALANCE = {
    "ex3 paper": (("ex3", {"bending": True, "inertia": "paper", "kinematics": "paper"}), 214.7525),
    "ex3 paper kinematics": (("ex3", {"kinematics": "paper"}), 146.4875),
    "ex3 bending": (("ex3", {"bending": True}), 29.19297),
    "ex1 dJ/dt": (("ex1", {"differentiate_inertia": True}), 740.862),
}


@pytest.mark.parametrize("label", PAPER_IMBALANCE)
def test_paper_variants_show_their_imbalance(label):
    (case, params), expected = PAPER_IMBALANCE[label]
    tr = simulate(case, params)
    W = np.abs(tr.extra["work"]).max()
    assert tr.energy_balance_error > 1e4 * CLOSE * W  # far above round-off
    assert tr.energy_balance_error == pytest.approx(expected, rel=1e-5)


#: J, the paying-out run of Fig. 5-6 under flux = paper: the braking flux's loss (docs/model.md)
PAPER_PAYOUT_EXCESS = 2467.931


def test_case2_paper_flux_paying_out_loses_rho_v3_more():
    """Paying out under ``flux = paper`` the braking flux dissipates rho |v|^3 beyond the ground
    loss: W - dE - L = int rho |v|^3 dt over the ground phase (= 2 L while v < 0)."""
    params = {"M": 30.0, "x0": 60.0, "flux": "paper"}
    tr = simulate("ex2", params)
    ref = R.cached("ex2", params)
    lost = _ground_loss(ref)
    excess = _balance(tr)[-1] - lost
    assert excess == pytest.approx(2 * lost, rel=1e-6)
    assert excess > 1e4 * CLOSE * np.abs(tr.extra["work"]).max()
    assert excess == pytest.approx(PAPER_PAYOUT_EXCESS, rel=1e-5)


@pytest.mark.parametrize("case, params, name", [
    ("ex3", {"kinematics": "approximate"}, "kinematics"),
    ("ex3", {"kinematics": 1}, "kinematics"),
    ("ex1", {"wound_gravity": "maybe"}, "wound_gravity"),
    ("ex1", {"phi_w": -0.1}, "phi_w"),
    ("ex1", {"phi_w": 2 * np.pi}, "phi_w"),
    ("ex1", {"phi_w": float("nan")}, "phi_w"),
    ("ex1", {"phi_w": "1"}, "phi_w"),
])
def test_new_options_refused_by_name(case, params, name):
    with pytest.raises(ParameterError) as err:
        simulate(case, params)
    assert err.value.name == name


def test_defaults_are_the_validated_values():
    from winchocp.models import get_model

    for case in ("ex2", "ex3"):
        for o in get_model(case).options:
            assert o.default == o.validated, (case, o.name)
            assert o.paper in o.choices and o.validated in o.choices
    opts = get_model("ex1").option_map
    assert opts["wound_gravity"].default is opts["wound_gravity"].paper is False
    assert opts["wound_gravity"].validated is True


def test_cases_lists_the_paper_and_validated_marks(capsys):
    assert main(["cases"]) == 0
    out = capsys.readouterr().out
    for line in ("paper: paper; validated: pickup (", "paper: paper; validated: exact (",
                 "paper: paper; validated: annulus (", "paper: true; validated: false (",
                 "paper: false; validated: true ("):
        assert line in out
    assert "option kinematics = exact|paper (default exact)" in out
    assert "phi_w" in out
