"""Inverse design: the largest tolerable bound, checked by plugging it back into Theorem 2."""

from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from utm.core import INVERSE_PARAMETERS, RadiusInputs, certify, max_tolerable
from utm.errors import DomainError

CASE_B = RadiusInputs(r_m=5, l=5, v_m=10, b=3, v_b=3, r_o=10, v_o=5, b_o=1, v_bo=1, T_s=0.01, tau_dm=1, theta_m=0.1)


def test_how_much_delay_for_twenty_metres() -> None:
    answer = max_tolerable(CASE_B, "tau_dm", 20.0)
    assert answer.status == "bounded"
    # r_s = 5.297 + 0.00556 + 5 tau + 4 = 20  ->  tau = (20 - 9.3027) / 5
    assert answer.max_value == pytest.approx((20.0 - 9.30275) / 5.0, abs=1e-4)
    assert float(certify(replace(CASE_B, tau_dm=answer.max_value)).r_s) == pytest.approx(20.0, abs=1e-9)


@pytest.mark.parametrize("parameter", INVERSE_PARAMETERS)
@given(budget=st.floats(min_value=14.5, max_value=200.0))
def test_answer_meets_the_budget_exactly(parameter: str, budget: float) -> None:
    answer = max_tolerable(CASE_B, parameter, budget)  # type: ignore[arg-type]
    assert answer.status == "bounded"
    assert answer.max_value is not None
    at_max = float(certify(replace(CASE_B, **{parameter: answer.max_value})).r_s)
    assert at_max <= budget + 1e-9 * budget
    if parameter != "theta_m" or answer.max_value < 0.999:
        assert at_max == pytest.approx(budget, rel=1e-9)


def test_budget_below_the_floor_is_infeasible() -> None:
    answer = max_tolerable(CASE_B, "b", 5.0)
    assert answer.status == "infeasible" and answer.max_value is None
    assert answer.r_s_at_zero > 5.0


def test_parameter_that_does_not_enter_is_unbounded() -> None:
    hovering = replace(CASE_B, v_o=0.0)
    assert max_tolerable(hovering, "tau_dm", 20.0).status == "unbounded"
    assert max_tolerable(replace(CASE_B, theta_m=0.0), "T_s", 20.0).status == "unbounded"


def test_theta_answer_stays_below_one() -> None:
    answer = max_tolerable(CASE_B, "theta_m", 1e9)
    assert answer.max_value is not None and 0 < answer.max_value < 1


def test_negative_budget_is_a_domain_error() -> None:
    with pytest.raises(DomainError) as info:
        max_tolerable(CASE_B, "b", -1.0)
    assert info.value.field == "budget"
