"""The uncertainty policy: 95 % scaling constants, category placement, bounds, and what a policy names."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats

from utm.errors import DomainError
from utm.wire import uncertainty as u
from utm.wire.accuracy import HORIZONTAL_BOUND_M, SPEED_BOUND_MPS, VERTICAL_BOUND_M, horizontal_bound, speed_bound


def test_scaling_constants_are_the_gaussian_95_percent_quantiles() -> None:
    # 2-D: the Rayleigh (chi with 2 degrees of freedom) 95 % quantile; 1-D: the two-sided normal one.
    assert pytest.approx(math.sqrt(stats.chi2.ppf(0.95, 2)), rel=1e-12) == u.K95_H
    assert pytest.approx(stats.norm.ppf(0.975), rel=1e-12) == u.K95_V
    assert u.K95_SPEED == u.K95_H


def test_policy_is_named_and_versioned_and_describes_its_guarantee() -> None:
    assert u.POLICY.id == u.POLICY_ID == "utm/containment-95@1.0.0"
    doc = u.POLICY.describe()
    assert doc["confidence"] == 0.95 and doc["bound_factor"] == 1.0
    assert "not hard bounds" in str(doc["guarantee"])
    assert {s.source for s in u.POLICY.sources} == {"adsb", "f3411", "mavlink", "px4-ulog"}
    assert u.POLICY.source("adsb").kind == u.CONTAINMENT_95
    assert u.POLICY.source("mavlink").kind == u.POLICY.source("px4-ulog").kind == u.SIGMA_1
    with pytest.raises(KeyError, match="no source 'ros2'"):
        u.POLICY.source("ros2")


@pytest.mark.parametrize(
    ("table", "place", "plus"),
    [
        (HORIZONTAL_BOUND_M, u.h_category_from_95, "HA10NMPlus"),
        (VERTICAL_BOUND_M, u.v_category_from_95, "VA150mPlus"),
        (SPEED_BOUND_MPS, u.speed_category_from_95, "SA10mpsPlus"),
    ],
)
def test_each_category_takes_figures_just_below_its_bound_and_not_at_it(table, place, plus) -> None:  # type: ignore[no-untyped-def]
    ordered = sorted(table.items(), key=lambda kv: kv[1])
    for k, (name, bound) in enumerate(ordered):
        assert place(math.nextafter(bound, 0.0)) == name
        # F3411 writes a category as "< X": a figure of exactly X is the next looser category
        assert place(bound) == (ordered[k + 1][0] if k + 1 < len(ordered) else plus)
    assert place(0.0) == ordered[0][0]
    assert place(1e12) == plus


@pytest.mark.parametrize("bad", [None, float("nan"), float("inf"), -1.0, -0.0001])
def test_unknown_figures_give_no_category(bad: float | None) -> None:
    for f in (u.h_category_from_95, u.v_category_from_95, u.speed_category_from_95):
        assert f(bad) is None
    for f in (u.h_category_from_sigma, u.v_category_from_sigma, u.speed_category_from_sigma):
        assert f(bad) is None


def test_sigma_figures_are_scaled_before_placement() -> None:
    # MAVLink h_acc 1.0 m (1-sigma) -> 2.45 m at 95 % -> HA3m; 1.3 m -> 3.18 m -> HA10m
    assert u.h_category_from_sigma(1.0) == "HA3m"
    assert u.h_category_from_sigma(1.3) == "HA10m"
    # v_acc 1.5 m -> 2.94 m -> VA3m; 1.6 m -> 3.14 m -> VA10m
    assert u.v_category_from_sigma(1.5) == "VA3m"
    assert u.v_category_from_sigma(1.6) == "VA10m"
    # vel_acc 0.1 m/s -> 0.245 -> SA03mps; 0.2 -> 0.49 -> SA1mps; 5 -> 12.2 -> SA10mpsPlus
    assert u.speed_category_from_sigma(0.1) == "SA03mps"
    assert u.speed_category_from_sigma(0.2) == "SA1mps"
    assert u.speed_category_from_sigma(5.0) == "SA10mpsPlus"


@given(st.floats(min_value=0.0, max_value=30_000.0), st.floats(min_value=0.0, max_value=30_000.0))
def test_placement_covers_the_figure_and_is_monotone(a: float, b: float) -> None:
    lo, hi = sorted((a, b))
    cat_lo, cat_hi = u.h_category_from_95(lo), u.h_category_from_95(hi)
    assert cat_lo is not None and cat_hi is not None
    if cat_hi != "HA10NMPlus":
        assert horizontal_bound(cat_hi) > hi  # the category's bound covers the figure
        assert horizontal_bound(cat_lo) <= horizontal_bound(cat_hi)
    s_cat = u.speed_category_from_sigma(lo / 3000.0)
    if s_cat != "SA10mpsPlus":
        assert s_cat is not None and speed_bound(s_cat) > u.K95_SPEED * lo / 3000.0


def test_bounds_from_categories_apply_the_factor_and_refuse_the_unknown() -> None:
    assert u.POLICY.position_bound("HA10m") == 10.0
    assert u.POLICY.position_bound("HA3m", "VA10m") == pytest.approx(math.hypot(3.0, 10.0))
    assert u.POLICY.rate_bound("SA1mps") == 1.0
    for bad in (None, "HAUnknown", "HA10NMPlus"):
        with pytest.raises(DomainError, match="accuracy_h"):
            u.POLICY.position_bound(bad)
    with pytest.raises(DomainError, match="speed_accuracy"):
        u.POLICY.rate_bound("SA10mpsPlus")


def test_adsb_codes_map_to_the_f3411_categories_that_are_their_tables() -> None:
    from utm.wire.accuracy import HORIZONTAL_BOUND_M, SPEED_BOUND_MPS, VERTICAL_BOUND_M
    from utm.wire.uncertainty import (
        NACP_TO_HA,
        NACV_TO_SA,
        h_category_from_nacp,
        speed_category_from_nacv,
        v_category_from_gva,
    )

    # DO-260B: NACp 11 is < 3 m, 9 is < 30 m, 1 is < 10 NM; NACv 4 is < 0.3 m/s; GVA 2 is <= 45 m
    assert [h_category_from_nacp(c) for c in (0, 1, 9, 11)] == ["HAUnknown", "HA10NM", "HA30m", "HA3m"]
    assert [speed_category_from_nacv(c) for c in (0, 1, 4)] == ["SAUnknown", "SA10mps", "SA03mps"]
    assert [v_category_from_gva(c) for c in (0, 1, 2, 3)] == ["VAUnknown", "VA150m", "VA45m", "VAUnknown"]
    # each higher code is a tighter bound
    for table, bounds in ((NACP_TO_HA, HORIZONTAL_BOUND_M), (NACV_TO_SA, SPEED_BOUND_MPS)):
        known = [bounds[c] for c in table[1:]]
        assert known == sorted(known, reverse=True) and len(set(known)) == len(known)
    assert VERTICAL_BOUND_M["VA45m"] < VERTICAL_BOUND_M["VA150m"]
    # anything that is no code of the table is no category (the bridge then keeps what it had)
    for bad in (None, -1, 12, 2.0, "9", True):
        assert h_category_from_nacp(bad) is None
    assert speed_category_from_nacv(5) is None and v_category_from_gva(4) is None
