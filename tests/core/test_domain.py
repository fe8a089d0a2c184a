"""Inputs outside the method's domain raise a DomainError that names the field."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from utm.core import RadiusInputs, certify, r_e, r_v
from utm.core.domain import as_array, check_nonnegative, check_positive, check_unit_interval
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


# The checks answer a value in range with two reductions (utm.core.domain); here each is compared with its
# element-wise definition -- the first non-finite element, else the first one out of range -- on arrays
# and scalars that mix the edges (NaN, +/-inf, -0.0, 0, 1, the smallest subnormal).
EDGES = [math.nan, math.inf, -math.inf, -0.0, 0.0, 5e-324, -5e-324, 0.5, 1.0, -1.0, 1e308, np.nextafter(1.0, 0.0)]
CHECKS = {
    "as_array": (as_array, None, ""),
    "check_nonnegative": (check_nonnegative, lambda a: a < 0, "must be >= 0"),
    "check_positive": (check_positive, lambda a: a <= 0, "must be > 0"),
    "check_unit_interval": (check_unit_interval, lambda a: (a < 0) | (a >= 1), "must be in [0, 1)"),
}


def _first(arr: np.ndarray, bad: np.ndarray) -> str:
    if arr.ndim == 0:
        return f"got {float(arr)!r}"
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    return f"got {float(arr[idx])!r} at index {idx[0] if len(idx) == 1 else idx}"


@settings(max_examples=400, deadline=None)
@given(
    st.sampled_from(sorted(CHECKS)),
    st.one_of(
        st.sampled_from(EDGES),
        st.lists(st.sampled_from(EDGES), max_size=6),
        st.lists(st.lists(st.sampled_from(EDGES), min_size=2, max_size=2), min_size=1, max_size=3),
    ),
)
def test_checks_agree_with_their_element_wise_definition(name: str, value: object) -> None:
    check, out_of_range, words = CHECKS[name]
    arr = np.asarray(value, dtype=np.float64)
    expected = None
    if not np.isfinite(arr).all():
        expected = f"must be finite, {_first(arr, ~np.isfinite(arr))}"
    elif out_of_range is not None and out_of_range(arr).any():
        expected = f"{words}, {_first(arr, out_of_range(arr))}"
    if expected is None:
        got = check("x", value)
        assert got.dtype == np.float64 and got.shape == arr.shape
        np.testing.assert_array_equal(got, arr)
    else:
        with pytest.raises(DomainError) as info:
            check("x", value)
        assert info.value.field == "x" and info.value.message == expected
