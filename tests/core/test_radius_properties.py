"""Property tests of the radius over the valid domain (hypothesis)."""

from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from utm.core import Fleet, RadiusInputs, certify, certify_fleet, filtered_rate_bound

bound = st.floats(min_value=0.0, max_value=50.0, allow_nan=False)
positive = st.floats(min_value=1e-3, max_value=50.0, allow_nan=False)
theta = st.floats(min_value=0.0, max_value=0.99, allow_nan=False)


@st.composite
def radius_inputs(draw: st.DrawFn) -> RadiusInputs:
    return RadiusInputs(
        r_m=draw(bound),
        l=draw(positive),
        v_m=draw(bound),
        b=draw(bound),
        v_b=draw(bound),
        r_o=draw(bound),
        v_o=draw(bound),
        b_o=draw(bound),
        v_bo=draw(bound),
        T_s=draw(positive),
        tau_dm=draw(bound),
        theta_m=draw(theta),
    )


MONOTONE_FIELDS = ["b", "b_o", "tau_dm", "theta_m", "T_s", "v_o"]


@given(radius_inputs(), st.sampled_from(MONOTONE_FIELDS), st.floats(min_value=0.0, max_value=10.0))
def test_r_s_is_non_decreasing_in_every_uncertainty_bound(inputs: RadiusInputs, field: str, step: float) -> None:
    value = float(getattr(inputs, field))
    bigger = min(value + step, 0.995) if field == "theta_m" else value + step
    more = replace(inputs, **{field: bigger})
    assert float(certify(more).r_s) >= float(certify(inputs).r_s)


@given(radius_inputs())
def test_r_s_never_below_the_no_uncertainty_radius(inputs: RadiusInputs) -> None:
    certain = replace(inputs, b=0.0, b_o=0.0, tau_dm=0.0, theta_m=0.0)
    assert float(certify(inputs).r_s) >= float(certify(certain).r_s)
    # and the no-uncertainty radius keeps the physical separation: r_s + r_o >= r_m + r_o
    assert float(certify(certain).r_s) >= float(inputs.r_m) - 1e-12


@st.composite
def fleets(draw: st.DrawFn) -> Fleet:
    n = draw(st.integers(min_value=2, max_value=7))

    def arr(strategy: st.SearchStrategy[float]) -> np.ndarray:
        return np.array(draw(st.lists(strategy, min_size=n, max_size=n)), dtype=np.float64)

    is_uav = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    is_uav[0] = True
    return Fleet(
        is_uav=is_uav,
        radius=arr(bound),
        l=arr(positive),
        v_m=arr(bound),
        b=arr(bound),
        v_b=arr(bound),
        v_o=arr(bound),
        T_s=arr(positive),
        tau_dm=arr(bound),
        theta_m=arr(theta),
        b_o=arr(bound),
        v_bo=arr(bound),
    )


@given(fleets())
@settings(max_examples=60)
def test_fleet_call_equals_scalar_call_pair_by_pair(fleet: Fleet) -> None:
    pairs = certify_fleet(fleet)
    n_uav = int(fleet.is_uav.sum())
    assert pairs.ownship.size == n_uav * (len(fleet) - 1)
    for k, (i, j) in enumerate(zip(pairs.ownship, pairs.obstacle, strict=True)):
        assert i != j and fleet.is_uav[i]
        v_o = (
            float(filtered_rate_bound(fleet.v_m[j], fleet.l[j], fleet.l[i])) if fleet.is_uav[j] else float(fleet.v_o[j])
        )
        scalar = certify(
            RadiusInputs(
                r_m=float(fleet.radius[i]),
                l=float(fleet.l[i]),
                v_m=float(fleet.v_m[i]),
                b=float(fleet.b[i]),
                v_b=float(fleet.v_b[i]),
                r_o=float(fleet.radius[j]),
                v_o=v_o,
                b_o=float(fleet.b_o[j]),
                v_bo=float(fleet.v_bo[j]),
                T_s=float(fleet.T_s[j]),
                tau_dm=float(fleet.tau_dm[j]),
                theta_m=float(fleet.theta_m[j]),
            )
        )
        # Same pure function, same operations: equal bit for bit, not approximately.
        assert pairs.result.r_s[k] == scalar.r_s
        assert pairs.result.r_e[k] == scalar.r_e
        assert pairs.result.condition_iii[k] == scalar.condition_iii
