"""Error estimates of event times (``error_estimate=True``) and the digits they support.

The estimate is the difference to a run at tolerances 100 times tighter; it is checked
against the true error, measured with a run at tolerances 1,000 times tighter still."""
from __future__ import annotations

import math

import pytest

from winchocp import ParameterError, simulate, simulate_many
from winchocp.simulation import supported_digits
from winchocp.simulation.estimates import with_errors


def test_estimate_of_an_ill_conditioned_time_is_its_error():
    """Fig. 14's run, 0.3 % above the threshold torque: the time to wind is known to about
    4e-5 s at rtol 1e-10, and the estimate says so."""
    tr = simulate("ex4", error_estimate=True)
    true = simulate("ex4", rtol=1e-13, atol=1e-15)
    err = abs(tr.t_final - true.t_final)
    assert 1e-6 < err < 1e-3
    assert 0.5 * err < tr.t_final_error < 2.0 * err
    assert tr.events[-1].name == "fully_wound" and tr.events[-1].t_error == tr.t_final_error
    assert all(e.t_error is not None and e.t_error < 1e-3 for e in tr.events)
    assert supported_digits(tr.t_final, tr.t_final_error) == "18.8429"


def test_well_conditioned_times_keep_their_digits():
    tr = simulate("ex1", {"M": 60.0}, method="cvodes", error_estimate=True)
    true = simulate("ex1", {"M": 60.0}, method="cvodes", rtol=1e-13, atol=1e-15)
    assert tr.t_final_error < 1e-8 and abs(tr.t_final - true.t_final) < 1e-8
    assert len(supported_digits(tr.t_final, tr.t_final_error).split(".")[1]) >= 8


def test_without_the_option_no_estimate():
    tr = simulate("ex1")
    assert tr.t_final_error is None and all(e.t_error is None for e in tr.events)
    assert tr.report()["t_final_error"] is None


@pytest.mark.parametrize("keep", ["trajectory", "summary"])
def test_batches_carry_estimates(keep):
    sets = [{"M": 50.0 + 2 * k} for k in range(10)]
    runs = simulate_many("ex1", sets, method="cvodes", keep=keep, error_estimate=True)
    for run in runs:
        assert run.t_final_error is not None and run.t_final_error < 1e-7
        assert all(e.t_error is not None for e in run.events)
    assert runs[0].to_dict()["t_final_error"] == runs[0].t_final_error


def test_an_outcome_that_differs_gives_an_infinite_error():
    wound, unwound = simulate("ex1", {"M": 60.0}), simulate("ex1", {"M": 40.0})
    (out,) = with_errors([wound], [unwound])
    assert math.isinf(out.t_final_error) and all(math.isinf(e.t_error) for e in out.events)
    assert supported_digits(out.t_final, out.t_final_error).endswith("?")


@pytest.mark.parametrize("value, error, shown", [
    (18.84291835617065, 3.8e-5, "18.8429"),   # 2 error = 7.6e-5 < half a unit of the 4th decimal
    (18.84291835617065, 5e-5, "18.843"),      # 1e-4 is not below 5e-5: three decimals
    (9.896724669, 2e-10, "9.896724669"),
    (1234.5, 3.0, "1234"),
    (1234.5, None, "1234.5"),
    (2.0, 0.0, "2.000000000000"),
])
def test_supported_digits(value, error, shown):
    assert supported_digits(value, error) == shown


@pytest.mark.parametrize("bad", ["yes", None, 2.5])
def test_error_estimate_is_a_flag(bad):
    with pytest.raises(ParameterError, match="error_estimate"):
        simulate("ex1", error_estimate=bad)
