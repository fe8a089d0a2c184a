"""Inputs outside the method's domain raise a DomainError that names the field."""

import math

import numpy as np
import pytest

from utm.core import RadiusInputs, certify, r_e, r_v
from utm.errors import DomainError

GOOD = dict(r_m=5, l=5, v_m=10, b=3, v_b=3, r_o=10, v_o=5, b_o=1, v_bo=1, T_s=0.01, tau_dm=1, theta_m=0.1)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("l", 0.0),
        ("l", -1.0),
        ("T_s", 0.0),
        ("T_s", -0.01),
        ("theta_m", 1.0),
        ("theta_m", 1.5),
        ("theta_m", -0.1),
        ("b", -1.0),
        ("b_o", -0.1),
        ("tau_dm", -1.0),
        ("v_m", -1.0),
        ("v_o", -2.0),
        ("v_b", -1.0),
        ("v_bo", -1.0),
        ("r_m", -1.0),
        ("r_o", -1.0),
        ("b", math.nan),
        ("l", math.inf),
        ("tau_dm", -math.inf),
        ("theta_m", math.nan),
        ("T_s", "fast"),
    ],
)
def test_out_of_domain_input_names_the_field(field: str, value: object) -> None:
    with pytest.raises(DomainError) as info:
        certify(RadiusInputs(**{**GOOD, field: value}))
    assert info.value.field == field


def test_array_error_points_at_the_offending_index() -> None:
    with pytest.raises(DomainError, match=r"index 2") as info:
        r_v(np.array([1.0, 2.0, 3.0]), 1.0, np.array([1.0, 1.0, 0.0]))
    assert info.value.field == "l"


def test_theta_close_to_one_is_finite_not_infinite() -> None:
    value = float(r_e(1 - 1e-12, 0.01, 1.0, 5.0, 0.0, 0.0))
    assert math.isfinite(value) and value > 0
