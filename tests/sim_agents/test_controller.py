"""Lemma 1 of the controller, checked numerically over many points of the sphere ||x|| = r_s + r_o."""

import numpy as np
import pytest

from sim_agents.controller import ControllerGains, avoidance_weight, command
from utm.errors import DomainError

N_POINTS = 2000


def _unit(rng, n):
    x = rng.normal(size=(n, 3))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def _single(rng, gains, n=N_POINTS, scale=1.0):
    """n independent ownships, each with one obstacle estimate at distance scale * R."""
    R = rng.uniform(1.0, 60.0, n)
    v_m = rng.uniform(0.5, 20.0, n)
    xi_hat = rng.normal(0, 200, (n, 3))
    goal = xi_hat + rng.normal(0, 100, (n, 3))  # goals in every direction, obstacle in the way or not
    u = _unit(rng, n)
    e_o = u * (scale * R)[:, None]
    c = command(xi_hat, goal, v_m, np.arange(n), e_o, R, gains)
    return c, e_o, R, v_m


@pytest.mark.parametrize("k_t", [0.0, 0.25, 1.0])
def test_lemma_1_on_the_sphere_one_obstacle(k_t):
    rng = np.random.default_rng(1)
    c, x, R, v_m = _single(rng, ControllerGains(k_p=2.0, band=5.0, k_t=k_t))
    assert np.all(np.linalg.norm(c, axis=1) <= v_m * (1 + 1e-12))
    # eq. (suffnece): x . c >= (r_s + r_o) v_m at every sampled point of C.
    assert np.all(np.einsum("ij,ij->i", x, c) >= R * v_m * (1 - 1e-12))


def test_inside_the_sphere_the_command_is_full_radial_escape():
    rng = np.random.default_rng(2)
    c, x, _R, v_m = _single(rng, ControllerGains(), scale=0.5)
    np.testing.assert_allclose(c, x / np.linalg.norm(x, axis=1, keepdims=True) * v_m[:, None], atol=1e-12)


def test_outside_the_band_the_obstacle_is_ignored():
    rng = np.random.default_rng(3)
    gains = ControllerGains(k_p=0.7, band=4.0)
    n = 500
    R = rng.uniform(1, 30, n)
    xi_hat = rng.normal(0, 50, (n, 3))
    goal = rng.normal(0, 50, (n, 3))
    v_m = np.full(n, 5.0)
    e_o = _unit(rng, n) * (R + gains.band + rng.uniform(0, 50, n))[:, None]
    c = command(xi_hat, goal, v_m, np.arange(n), e_o, R, gains)
    free = command(xi_hat, goal, v_m, np.zeros(0, np.intp), np.zeros((0, 3)), np.zeros(0), gains)
    np.testing.assert_allclose(c, free, rtol=0, atol=1e-12)
    # Goal seeking is sat(k_p (goal - xi_hat)).
    raw = 0.7 * (goal - xi_hat)
    norm = np.linalg.norm(raw, axis=1, keepdims=True)
    np.testing.assert_allclose(free, raw * np.minimum(1, 5.0 / norm), atol=1e-12)


def test_switching_is_continuous_across_the_band():
    R = np.array([10.0])
    for d0 in (10.0, 13.0):  # both edges of a band of 3 m
        w = avoidance_weight(np.array([d0 - 1e-9, d0, d0 + 1e-9]), R, 3.0)
        assert np.ptp(w) < 1e-8
    d = np.linspace(5, 20, 3001)
    w = avoidance_weight(d, np.full_like(d, 10.0), 3.0)
    assert w[0] == 1.0 and w[-1] == 0.0 and np.all(np.diff(w) <= 0)
    assert np.max(np.abs(np.diff(w, 2))) < 1e-4  # C^1: a kink would give ~ step * slope jump = 2e-3


def test_command_is_continuous_in_the_estimate():
    rng = np.random.default_rng(4)
    gains = ControllerGains(band=3.0)
    n = 400
    R = np.full(n, 20.0)
    xi_hat = rng.normal(0, 10, (n, 3))
    goal = rng.normal(0, 100, (n, 3))
    v_m = np.full(n, 10.0)
    e_o = _unit(rng, n) * rng.uniform(15, 30, n)[:, None]
    c0 = command(xi_hat, goal, v_m, np.arange(n), e_o, R, gains)
    c1 = command(xi_hat, goal, v_m, np.arange(n), e_o + 1e-7 * _unit(rng, n), R, gains)
    assert np.max(np.linalg.norm(c1 - c0, axis=1)) < 1e-4


def _multi(rng, m, others_scale_lo, others_scale_hi, gains, n=N_POINTS):
    """n ownships, each with obstacle 0 on its sphere and m - 1 others at distances in [lo, hi] * (R + band)."""
    R = rng.uniform(5.0, 40.0, (n, m))
    v_m = rng.uniform(1.0, 15.0, n)
    xi_hat = rng.normal(0, 100, (n, 3))
    goal = rng.normal(0, 100, (n, 3))
    dist = rng.uniform(others_scale_lo, others_scale_hi, (n, m)) * (R + gains.band)
    dist[:, 0] = R[:, 0]
    e_o = _unit(rng, n * m).reshape(n, m, 3) * dist[..., None]
    own = np.repeat(np.arange(n), m)
    c = command(xi_hat, goal, v_m, own, e_o.reshape(-1, 3), R.ravel(), gains)
    return c, e_o, R, v_m, dist


@pytest.mark.parametrize("m", [2, 3, 6])
def test_lemma_1_several_obstacles_others_outside_their_bands(m):
    """Guaranteed: exact Lemma 1 for obstacle k where every other obstacle is outside its band."""
    rng = np.random.default_rng(10 + m)
    gains = ControllerGains(band=4.0, k_t=0.25)
    c, e_o, R, v_m, _ = _multi(rng, m, 1.0, 3.0, gains)
    x = e_o[:, 0]
    assert np.all(np.einsum("ij,ij->i", x, c) >= R[:, 0] * v_m * (1 - 1e-12))
    assert np.all(np.linalg.norm(c, axis=1) <= v_m * (1 + 1e-12))


def test_several_obstacles_in_band_escape_still_grows_with_one_other():
    """One other obstacle inside its band: u_k . c > 0 unless it sits exactly opposite on its own sphere."""
    rng = np.random.default_rng(20)
    gains = ControllerGains(band=4.0)
    c, e_o, R, v_m, dist = _multi(rng, 2, 0.0, 1.0, gains)
    in_band = dist[:, 1] < R[:, 1] + gains.band
    assert in_band.mean() > 0.5
    x = e_o[:, 0]
    rate = np.einsum("ij,ij->i", x, c) / np.linalg.norm(x, axis=1)
    u0 = x / np.linalg.norm(x, axis=1, keepdims=True)
    u1 = e_o[:, 1] / np.linalg.norm(e_o[:, 1], axis=1, keepdims=True)
    w1 = avoidance_weight(dist[:, 1], R[:, 1], gains.band)
    expected = v_m * (1 + w1 * np.einsum("ij,ij->i", u0, u1)) / np.linalg.norm(u0 + w1[:, None] * u1, axis=1)
    np.testing.assert_allclose(rate, expected, rtol=1e-9, atol=1e-9)
    assert np.all(rate > 0)
    assert np.all(np.linalg.norm(c, axis=1) <= v_m * (1 + 1e-12))


def test_surrounded_no_controller_can_escape_both():
    """Two obstacles exactly opposite, both on their spheres (Fig. surround): Lemma 1 cannot hold for both."""
    x = np.array([[10.0, 0, 0], [-10.0, 0, 0]])
    own, R, v_m = np.array([0, 0]), np.array([10.0, 10.0]), np.array([5.0])
    c = command(np.zeros((1, 3)), np.array([[0, 50.0, 0]]), v_m, own, x, R, ControllerGains())
    rates = x @ c[0]
    assert min(rates) < 10.0 * 5.0  # at least one obstacle's Lemma 1 inequality fails: the set F matters


def test_closed_loop_worst_case_obstacle_never_enters_the_sphere():
    """Lemma 1 => Assumption 3: against an obstacle with ||xi_o'|| <= v_m pushing straight in, ||xi~|| >= R."""
    rng = np.random.default_rng(5)
    gains = ControllerGains(band=2.0, k_t=0.25)
    n, R, v_m, h = 100, 15.0, 8.0, 2e-3
    x = _unit(rng, n) * rng.uniform(R, R + 3, n)[:, None]  # xi~ = xi - xi_o
    xi = rng.normal(0, 10, (n, 3))
    goal = xi - x * 3  # goal beyond the obstacle: the goal term pulls inward too
    for _ in range(1500):
        c = command(xi, goal, np.full(n, v_m), np.arange(n), x, np.full(n, R), gains)
        # The obstacle's best push: xi_o' = v_m u (straight at the ownship), so xi~' = c - v_m u.
        u = x / np.linalg.norm(x, axis=1, keepdims=True)
        xi = xi + c * h
        x = x + (c - v_m * u) * h
    assert np.min(np.linalg.norm(x, axis=1)) >= R - v_m * h


def test_gains_are_validated():
    with pytest.raises(DomainError, match="band"):
        ControllerGains(band=0.0)
    with pytest.raises(DomainError, match="k_p"):
        ControllerGains(k_p=float("nan"))
