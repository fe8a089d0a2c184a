"""Hold-last-value against the averaged model of Assumption 2."""

import numpy as np
import pytest

from utm.paper.assumption import averaged_model, check_assumption, hold_last_value


def _ramp(k0: int, K: int, h: float, v: float) -> np.ndarray:
    t = (np.arange(K) + k0) * h
    return np.stack([v * t, np.zeros_like(t), np.zeros_like(t)], axis=1)


def test_averaged_model_lags_a_ramp_by_v_over_a() -> None:
    h, a, v = 0.01, 50.0, 3.0
    y = _ramp(0, 2000, h, v)
    x = averaged_model(y, h, a)
    # x' = -a (x - v t) settles to x = v t - v / a; FOH integration is exact for a ramp.
    assert x[-1, 0] == pytest.approx(y[-1, 0] - v / a, abs=1e-9)
    assert np.all(x[:, 1] == 0)


def test_lossless_hold_is_the_delayed_input() -> None:
    xi = _ramp(-50, 300, 0.01, 2.0)
    held, arrived = hold_last_value(xi, -50, 1, 20, 0.0, np.random.default_rng(0))
    assert arrived[20:].all()
    np.testing.assert_array_equal(held[20:], xi[:-20])


def test_case_b_error_is_lattice_valued_and_not_normal() -> None:
    h, k0 = 0.01, -200
    xi = _ramp(k0, 1200 - k0, h, -5.0)
    c = check_assumption(
        "ramp", xi, k0, h, T_s=0.01, tau_d=1.0, theta=0.1, v_o=5.0, b_o=1.0, v_bo=1.0, seed=3, mc_samples=99
    )
    assert c.distinct_values <= 12  # whole packets of lag: a handful of values
    assert c.ks_p_lilliefors < 0.05
    assert c.max_norm <= c.b_o  # the position bound holds ...
    assert c.max_norm > c.loss_term  # ... but not the mean-lag loss term of r_e
    assert c.max_rate > c.v_bo  # and the step of a held value exceeds v_bo
    # after n lost packets the next one moves the held value n v_o T_s further than the averaged model
    assert c.max_rate == pytest.approx(c.longest_streak * 5.0, rel=0.02)
