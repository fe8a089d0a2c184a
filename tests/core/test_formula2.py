"""Formula 2 (docs/formula2.md): the held-age bound, loss-run probabilities, the radius and its inverse."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from utm.core import (
    FORMULA_1,
    FORMULA_2,
    HELD_AGE_INVERSE_PARAMETERS,
    RadiusInputs,
    age_bound,
    certify,
    certify_held_age,
    formula_info,
    max_tolerable_held_age,
    monitor_threshold,
    n_max_for_risk,
    packets_per_hour,
    run_probability_bound,
    run_probability_gilbert_elliott,
    run_probability_iid,
    safety_threshold,
    separation_core,
)
from utm.errors import DomainError

CASE_B = RadiusInputs(r_m=5, l=5, v_m=10, b=3, v_b=3, r_o=10, v_o=5, b_o=1, v_bo=1, T_s=0.01, tau_dm=1, theta_m=0.1)


# -- Lemma 1: the held age ------------------------------------------------------------------------


def test_age_bound_value_and_domain() -> None:
    assert float(age_bound(0.3, 0.2, 4)) == pytest.approx(0.3 + 5 * 0.2)
    for bad in (-1, 1.5, float("nan")):
        with pytest.raises(DomainError) as err:
            age_bound(0.3, 0.2, bad)
        assert err.value.field == "n_max"
    with pytest.raises(DomainError):
        age_bound(0.3, 0.0, 1)


@pytest.mark.parametrize("n", [0, 1, 3, 7])
def test_held_age_stays_below_the_bound_and_reaches_it(n: int) -> None:
    """Lemma 1 by simulation: at most n losses in a row, delays in (0, tau], the newest packet kept."""
    rng = np.random.default_rng(n)
    T, tau, K = 0.1, 0.35, 4000
    lost = rng.random(K) < 0.5
    run = 0
    for k in range(K):  # cap the runs at n: the premise of the lemma
        run = run + 1 if lost[k] else 0
        if run > n:
            lost[k], run = False, 0
    send = np.arange(K) * T
    arrive = send + rng.uniform(1e-6, tau, K)
    at_bound = rng.random(K) < 0.2  # a fifth exactly at the delay bound
    arrive[at_bound] = send[at_bound] + tau
    t_grid = np.arange((n + 1) * T + tau, (K - 1) * T, T / 7)
    ok = ~lost
    order = np.argsort(arrive[ok])
    arr, idx = arrive[ok][order], np.flatnonzero(ok)[order]
    newest = np.maximum.accumulate(idx)  # highest sequence number received by each arrival
    pos = np.searchsorted(arr, t_grid, side="right") - 1
    age = t_grid - send[newest[pos]]
    bound = float(age_bound(tau, T, n))
    assert age.max() <= bound + 1e-9  # strictly below, but for the rounding of an arrival exactly at t
    assert age.max() > bound - 2 * T / 7  # and the bound is nearly reached: it is not loose


# -- loss-run probabilities -----------------------------------------------------------------------


def _brute_iid(theta: float, N: int, n: int) -> float:
    total = 0.0
    for pattern in itertools.product((0, 1), repeat=N):
        longest = max((len(list(g)) for bit, g in itertools.groupby(pattern) if bit), default=0)
        if longest > n:
            k = sum(pattern)
            total += theta**k * (1 - theta) ** (N - k)
    return total


@pytest.mark.parametrize(("theta", "N", "n"), [(0.3, 10, 0), (0.3, 10, 2), (0.6, 12, 3), (0.1, 9, 1), (0.5, 8, 8)])
def test_iid_run_probability_is_exact_and_the_union_bound_covers_it(theta: float, N: int, n: int) -> None:
    exact = run_probability_iid(theta, N, n)
    assert exact == pytest.approx(_brute_iid(theta, N, n), abs=1e-12)
    assert run_probability_bound(theta, N, n) >= exact - 1e-15


def _brute_ge(p_gb: float, p_bg: float, lg: float, lb: float, N: int, n: int) -> float:
    pi_bad = p_gb / (p_gb + p_bg)
    move = {(0, 0): 1 - p_gb, (0, 1): p_gb, (1, 0): p_bg, (1, 1): 1 - p_bg}
    loss = (lg, lb)
    total = 0.0
    for states in itertools.product((0, 1), repeat=N):
        p_states = (pi_bad if states[0] else 1 - pi_bad) * math.prod(move[a, b] for a, b in itertools.pairwise(states))
        for pattern in itertools.product((0, 1), repeat=N):
            longest = max((len(list(g)) for bit, g in itertools.groupby(pattern) if bit), default=0)
            if longest > n:
                total += p_states * math.prod(
                    loss[c] if x else 1 - loss[c] for c, x in zip(states, pattern, strict=True)
                )
    return total


@pytest.mark.parametrize("n", [0, 1, 3])
def test_gilbert_elliott_run_probability_is_exact(n: int) -> None:
    args = (0.2, 0.3, 0.05, 0.7)
    assert run_probability_gilbert_elliott(*args, 7, n) == pytest.approx(_brute_ge(*args, 7, n), abs=1e-12)


def test_bursts_break_the_iid_formula() -> None:
    """At the same mean loss, a bursty channel has long runs far more often (why the i.i.d. risk must not be used)."""
    p_gb, p_bg, lg, lb = 0.05, 0.3, 0.0, 0.8
    mean = (p_gb * lb + p_bg * lg) / (p_gb + p_bg)
    N = packets_per_hour(0.2)
    assert run_probability_gilbert_elliott(p_gb, p_bg, lg, lb, N, 10) > 0.9
    assert run_probability_iid(mean, N, 10) < 1e-6


@pytest.mark.parametrize(("n", "expected"), [(10, 2.9e-4), (14, 4.7e-7), (18, 7.5e-10)])
def test_issue_figures_per_flight_hour(n: int, expected: float) -> None:
    """T_s = 0.2 s, theta = 0.2, one hour: the figures quoted in docs/formula2.md."""
    N = packets_per_hour(0.2)
    assert N == 18_000
    assert run_probability_bound(0.2, N, n) == pytest.approx(expected, rel=0.03)
    assert run_probability_iid(0.2, N, n) == pytest.approx(expected, rel=0.03)


@given(
    theta=st.floats(0.01, 0.9),
    T_s=st.sampled_from([0.01, 0.1, 0.2, 0.5, 1.0]),
    risk=st.floats(1e-12, 0.1),
)
@settings(max_examples=60, deadline=None)
def test_n_max_for_risk_is_the_smallest_run_that_meets_the_risk(theta: float, T_s: float, risk: float) -> None:
    n, stated = n_max_for_risk(theta, T_s, risk)
    N = packets_per_hour(T_s)
    assert stated == run_probability_bound(theta, N, n) <= risk
    if n > 0:
        assert run_probability_bound(theta, N, n - 1) > risk


def test_n_max_for_risk_refuses_what_means_nothing() -> None:
    for theta, risk, field in ((1.0, 1e-6, "theta_m"), (0.1, 0.0, "risk_per_hour"), (0.1, 1.0, "risk_per_hour")):
        with pytest.raises(DomainError) as err:
            n_max_for_risk(theta, 0.1, risk)
        assert err.value.field == field
    assert n_max_for_risk(0.0, 0.1, 1e-6) == (0, 0.0)


def test_n_max_for_risk_takes_a_subnormal_risk() -> None:
    """risk / N underflowed to 0 and the start guess took log(0) (found by the API's long schemathesis run)."""
    n, stated = n_max_for_risk(0.5, 0.1, 5e-324)
    assert stated <= 5e-324
    assert run_probability_bound(0.5, packets_per_hour(0.1), n - 1) > 5e-324


# -- the radius -----------------------------------------------------------------------------------


def test_case_b_under_formula_2_by_hand() -> None:
    n = 11
    a_max = 1.0 + (n + 1) * 0.01
    S = math.sqrt(15**2 + 3**2)  # r_v = (10 + 5) / 5
    r_e = (5 + 1) * a_max + 3 + 1
    res = certify_held_age(CASE_B, n)
    assert float(res.r_s) == pytest.approx(S + r_e - 10, abs=1e-12)
    assert float(res.age_bound) == pytest.approx(a_max)
    assert bool(res.condition_iii) and float(res.r_v) == pytest.approx(3.0)
    assert float(certify(CASE_B).r_s) == pytest.approx(14.3026, abs=1e-4)  # formula 1 unchanged


@given(st.integers(0, 50), st.floats(0.01, 1.0), st.floats(0.0, 2.0))
@settings(max_examples=50, deadline=None)
def test_formula_2_vectorised_is_the_scalar_one_and_grows_with_the_run(n: int, T_s: float, tau: float) -> None:
    one = replace(CASE_B, T_s=T_s, tau_dm=tau)
    many = replace(CASE_B, T_s=np.full(3, T_s), tau_dm=np.full(3, tau))
    r1 = float(certify_held_age(one, n).r_s)
    rn = certify_held_age(many, np.array([n, n, n + 1])).r_s
    assert rn[0] == rn[1] == r1
    assert rn[2] > r1


def test_thresholds_of_theorems_a_and_a_prime() -> None:
    S = float(separation_core(5, 10, 3))
    assert float(safety_threshold(5, 10, 5, 10, 5, 3, 1, 0.4)) == pytest.approx(S + 4 + 5 * 0.4)
    # the monitor adds the ownship's age at v_m; clock skew (negative ages) counts as 0
    assert float(monitor_threshold(S, 3, 1, 10, 0.2, 5, 0.4)) == pytest.approx(S + 4 + 2 + 2)
    assert float(monitor_threshold(S, 3, 1, 10, -0.1, 5, -0.1)) == pytest.approx(S + 4)


@given(
    a_own=st.floats(0, 3),
    a_o=st.floats(0, 3),
    u=st.lists(st.floats(-1, 1), min_size=12, max_size=12),
)
@settings(max_examples=200, deadline=None)
def test_theorem_a_prime_holds_for_any_motion_within_the_bounds(a_own: float, a_o: float, u: list[float]) -> None:
    """Held estimates of two vehicles that moved within their bounds since: the true distance is at least
    ``||e_mon||`` minus what Theorem A' subtracts, and the worst motion reaches it."""
    v_m, v_o, b, b_o = 10.0, 5.0, 3.0, 1.0
    vec = np.asarray(u).reshape(4, 3)
    unit = vec / np.maximum(np.linalg.norm(vec, axis=1, keepdims=True), 1e-9)
    scale = np.abs(vec[:, 0])  # fraction of each bound used, in [0, 1]
    xi_true_own, xi_true_obs = np.array([0.0, 0.0, 0.0]), np.array([40.0, 5.0, 0.0])
    held_own = xi_true_own + unit[0] * scale[0] * v_m * a_own + unit[1] * scale[1] * b
    held_obs = xi_true_obs + unit[2] * scale[2] * v_o * a_o + unit[3] * scale[3] * b_o
    e_mon = float(np.linalg.norm(held_own - held_obs))
    slack = float(monitor_threshold(0.0, b, b_o, v_m, a_own, v_o, a_o))
    assert float(np.linalg.norm(xi_true_own - xi_true_obs)) >= e_mon - slack - 1e-9


# -- inverse design -------------------------------------------------------------------------------


@pytest.mark.parametrize("parameter", [p for p in HELD_AGE_INVERSE_PARAMETERS if p not in ("n_max", "theta_m")])
def test_inverse_answers_fit_the_budget_exactly(parameter: str) -> None:
    ans = max_tolerable_held_age(CASE_B, 5, parameter, 20.0)  # type: ignore[arg-type]
    assert ans.status == "bounded" and ans.max_value is not None
    back = float(certify_held_age(replace(CASE_B, **{parameter: ans.max_value}), 5).r_s)
    assert back == pytest.approx(20.0, abs=1e-9)


def test_inverse_n_max_and_theta_m() -> None:
    ans = max_tolerable_held_age(CASE_B, 0, "n_max", 20.0)
    assert ans.max_value is not None
    n = int(ans.max_value)
    assert float(certify_held_age(CASE_B, n).r_s) <= 20.0 < float(certify_held_age(CASE_B, n + 1).r_s)
    th = max_tolerable_held_age(CASE_B, 0, "theta_m", 20.0, risk_per_hour=1e-6)
    assert th.max_value is not None and 0 < th.max_value < 1
    N = packets_per_hour(0.01)
    assert run_probability_bound(th.max_value, N, n) <= 1e-6 < run_probability_bound(th.max_value * 1.001, N, n)
    with pytest.raises(DomainError) as err:
        max_tolerable_held_age(CASE_B, 0, "theta_m", 20.0)
    assert err.value.field == "risk_per_hour"
    assert max_tolerable_held_age(CASE_B, 5, "tau_dm", 1.0).status == "infeasible"


def test_every_certificate_can_say_which_formula_and_tau_dm_meaning() -> None:
    assert formula_info(FORMULA_1.name) is FORMULA_1 and formula_info(FORMULA_2.name) is FORMULA_2
    assert FORMULA_1.tau_dm_meaning == FORMULA_2.tau_dm_meaning
    assert FORMULA_2.tau_dm_meaning.startswith("transport delay")
    with pytest.raises(DomainError) as err:
        formula_info("theorem-9")
    assert err.value.field == "formula"
