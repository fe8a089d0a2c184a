"""Theorem A on a recording (utm.audit.proof): what the recorded broadcasts prove about a pair afterwards."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from utm.audit.evidence import Track
from utm.audit.proof import proof_margin

T0 = 1_800_000_000_000_000_000
INPUTS = {"l": 2.0, "r_m": 1.0, "r_o": 1.0, "v_m": 4.0, "v_o": 3.0, "b": 0.5, "b_o": 0.25}
S = math.sqrt(2.0**2 + ((4.0 + 3.0) / 2.0) ** 2)


def _margin(own: Track, obs: Track) -> tuple[float, int] | None:
    i = INPUTS
    return proof_margin(
        own, obs, l_own=i["l"], r_m=i["r_m"], r_o=i["r_o"], v_m=i["v_m"], v_o=i["v_o"], b=i["b"], b_o=i["b_o"]
    )


def _track(t_s: np.ndarray, pos: np.ndarray, vel: np.ndarray, delay_s: float = 0.5) -> Track:
    send = (T0 + t_s * 1e9).astype(np.int64)
    return Track(send + int(delay_s * 1e9), send, np.arange(t_s.size), pos, vel)


def test_two_hovering_vehicles_by_hand() -> None:
    t = np.arange(0, 50) * 0.1
    own = _track(t, np.zeros((t.size, 3)), np.zeros((t.size, 3)))
    obs = _track(t + 0.03, np.tile([30.0, 0.0, 0.0], (t.size, 1)), np.zeros((t.size, 3)))
    result = _margin(own, obs)
    assert result is not None
    margin, _ = result
    # 30 m apart, minus the noise bounds, v_o times 30 ms, (v_m + v_o) times half of 0.1 s, and S
    assert margin == pytest.approx(30.0 - 0.75 - 3.0 * 0.03 - 7.0 * 0.05 - S)


def test_a_crossing_cannot_be_proved_and_one_sample_proves_nothing() -> None:
    t = np.arange(0, 100) * 0.1
    own = _track(t, np.zeros((t.size, 3)), np.zeros((t.size, 3)))
    x = -15.0 + 3.0 * t
    obs = _track(t, np.column_stack([x, np.zeros_like(x), np.zeros_like(x)]), np.tile([3.0, 0, 0], (t.size, 1)))
    result = _margin(own, obs)
    assert result is not None and result[0] < 0
    assert _margin(_track(t[:1], np.zeros((1, 3)), np.zeros((1, 3))), obs) is None


@given(
    period=st.sampled_from([0.05, 0.1, 0.5, 1.0]),
    lost=st.floats(0.0, 0.6),
    obs_lost=st.floats(0.0, 0.95),
    miss=st.floats(-1.5, 2.0),
    speed=st.floats(0.5, 3.0),
    turn=st.floats(0.0, 1.0),
    head_on=st.booleans(),
    seed=st.integers(0, 10_000),
)
@settings(max_examples=300, deadline=None)
# cases that each fail if one term of the margin is dropped (noise, the ownship gap, the obstacle's time apart)
@example(period=0.1, lost=0.0, obs_lost=0.0, miss=-0.3, speed=2.0, turn=0.3, head_on=True, seed=0)
@example(period=0.1, lost=0.0, obs_lost=0.9, miss=-0.3, speed=2.0, turn=0.5, head_on=True, seed=1)
@example(period=0.1, lost=0.0, obs_lost=0.9, miss=-1.0, speed=2.0, turn=0.3, head_on=True, seed=1)
def test_a_proof_is_never_wrong(
    period: float, lost: float, obs_lost: float, miss: float, speed: float, turn: float, head_on: bool, seed: int
) -> None:
    """Worst cases for a proof, within the speed bounds, every broadcast's noise pushing the two estimates
    apart at its full bound: the obstacle passes the hovering ownship at ``S + miss`` (inside S for
    ``miss < 0``), or both fly head-on at full speed and turn back at ``S + miss`` at a time between two
    broadcasts.  Where the margin is >= 0, the true filtered distance stays >= S at every instant between
    the first and last ownship broadcast (fine grid); dropping any term of the margin breaks this."""
    rng = np.random.default_rng(seed)
    fine = np.arange(0.0, 20.0, 0.01)
    if head_on:  # closing at v_m + v_o until t*, then opening: the minimum falls between broadcasts
        t_star = 10.0 + turn * period
        x_own = -4.0 * np.abs(fine - t_star)
        x_obs = S + miss + 3.0 * np.abs(fine - t_star)
        xi_own = np.column_stack([x_own, np.zeros((fine.size, 2))])
        xi_obs = np.column_stack([x_obs, np.zeros((fine.size, 2))])
    else:
        xi_own = np.zeros((fine.size, 3))
        xi_obs = np.column_stack([speed * (fine - 10.0), np.full(fine.size, S + miss), np.zeros(fine.size)])

    def broadcasts(xi: np.ndarray, other: np.ndarray, b: float, phase: float, lost: float) -> Track:
        t = np.arange(phase, 20.0, period)
        keep = rng.random(t.size) >= lost
        keep[[0, -1]] = True
        k = np.minimum((t[keep] / 0.01).round().astype(int), fine.size - 1)
        away = xi[k] - other[k]
        away /= np.linalg.norm(away, axis=1, keepdims=True)
        # broadcast p and v with v = 0: then xi_hat = p_hat, the filtered position plus noise of norm b
        return _track(fine[k], xi[k] + b * away, np.zeros((k.size, 3)))

    own = broadcasts(xi_own, xi_obs, 0.5, 0.0, lost)
    obs = broadcasts(xi_obs, xi_own, 0.25, float(rng.uniform(0, period)), obs_lost)
    result = _margin(own, obs)
    assert result is not None
    lo, hi = own.send_ns.min(), own.send_ns.max()
    span = (T0 + fine * 1e9 >= lo) & (T0 + fine * 1e9 <= hi)
    true = np.linalg.norm(xi_own[span] - xi_obs[span], axis=1)
    if result[0] >= 0:
        assert true.min() >= S - 1e-6
