"""Exact ZOH integration of p' = v, v' = -l (v - v_c) against a numerical ODE solution."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from sim_agents.dynamics import filtered_position, propagate, saturate


def _reference(p, v, v_c, l, h):
    """scipy's adaptive RK45 at tight tolerance on the same held command."""

    def rhs(_t, y):
        vel = y[3:]
        return np.concatenate([vel, -l * (vel - v_c)])

    sol = solve_ivp(rhs, (0.0, h), np.concatenate([p, v]), rtol=1e-12, atol=1e-12, method="DOP853")
    return sol.y[:3, -1], sol.y[3:, -1]


@pytest.mark.parametrize("h", [0.01, 0.1, 1.0, 5.0])
def test_propagate_matches_ode_solver(h):
    rng = np.random.default_rng(7)
    n = 6
    p = rng.normal(0, 50, (n, 3))
    v = rng.normal(0, 5, (n, 3))
    v_c = rng.normal(0, 5, (n, 3))
    l = rng.uniform(0.2, 8.0, n)
    p1, v1 = propagate(p, v, v_c, l, h)
    for i in range(n):
        p_ref, v_ref = _reference(p[i], v[i], v_c[i], l[i], h)
        np.testing.assert_allclose(p1[i], p_ref, rtol=0, atol=1e-8)
        np.testing.assert_allclose(v1[i], v_ref, rtol=0, atol=1e-9)


def test_filtered_position_moves_by_exactly_v_c_h():
    """eq. (omodel): xi' = v_c, so a held command moves xi by v_c h whatever p, v and l are."""
    rng = np.random.default_rng(3)
    n, h = 50, 0.05
    p = rng.normal(0, 100, (n, 3))
    v = rng.normal(0, 10, (n, 3))
    l = rng.uniform(0.5, 10.0, n)
    for _ in range(200):
        v_c = saturate(rng.normal(0, 10, (n, 3)), np.full(n, 8.0))
        xi0 = filtered_position(p, v, l)
        p, v = propagate(p, v, v_c, l, h)
        np.testing.assert_allclose(filtered_position(p, v, l) - xi0, v_c * h, rtol=0, atol=1e-10)


def test_speed_stays_within_v_m_proposition_1():
    """Proposition 1: ||v(0)|| <= v_m and saturated commands keep ||v(t)|| <= v_m."""
    rng = np.random.default_rng(11)
    n = 200
    v_m = rng.uniform(1, 20, n)
    v = saturate(rng.normal(0, 30, (n, 3)), v_m)
    p = np.zeros((n, 3))
    l = rng.uniform(0.5, 10, n)
    for _ in range(300):
        v_c = saturate(rng.normal(0, 40, (n, 3)), v_m)
        p, v = propagate(p, v, v_c, l, 0.07)
        assert np.all(np.linalg.norm(v, axis=1) <= v_m * (1 + 1e-12))


def test_small_l_h_loses_no_digits():
    # (1 - e^{-l h}) / l -> h as l h -> 0; expm1 keeps it exact where 1 - exp would cancel.
    p1, _ = propagate(np.zeros((1, 3)), np.array([[1.0, 0, 0]]), np.zeros((1, 3)), np.array([1e-12]), 1.0)
    assert p1[0, 0] == pytest.approx(1.0 - 0.5e-12, rel=1e-14)


vec = st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=3, max_size=3)


@settings(max_examples=200, deadline=None)
@given(vec, st.one_of(st.just(0.0), st.floats(1e-6, 100, allow_nan=False)))
def test_saturate_bounds_and_keeps_direction(x, v_m):
    c = np.array([x])
    out = saturate(c, np.array([v_m]))
    norm_in, norm_out = np.linalg.norm(c), np.linalg.norm(out)
    assert norm_out <= v_m * (1 + 1e-12) + 1e-300
    if norm_in <= v_m:
        np.testing.assert_array_equal(out, c)
    elif v_m > 0:
        np.testing.assert_allclose(out[0] / norm_out, c[0] / norm_in, atol=1e-12)
