"""Small Monte Carlo runs: the guarantee where its assumptions hold, and the sim can see collisions."""

from dataclasses import replace

import numpy as np
import pytest

from sim_agents import Engine
from utm.core import RadiusInputs, certify, filtered_rate_bound
from utm.errors import DomainError
from utm.paper.batch import STRAIGHT, EncounterSet, fly
from utm.paper.crosscheck import encounter_scenario
from utm.paper.encounters import sample_encounters
from utm.paper.montecarlo import smallest_safe_fraction


def _head_on(fraction: float) -> EncounterSet:
    """One hovering ownship, one straight obstacle aimed at it, no uncertainty (Table I case A)."""
    cert = certify(
        RadiusInputs(r_m=5, l=5, v_m=10, b=0, v_b=0, r_o=10, v_o=5, b_o=0, v_bo=0, T_s=0.02, tau_dm=0.02, theta_m=0)
    )
    R = float(cert.r_s_plus_r_o)
    one = np.ones((1, 2))
    enc = EncounterSet(
        p0=np.array([[[0.0, 0.0, 100.0], [60.0, 0.0, 100.0]]]),
        v0=np.array([[[0.0, 0.0, 0.0], [-5.0, 0.0, 0.0]]]),
        goal=np.array([[[0.0, 0.0, 100.0], [-60.0, 0.0, 100.0]]]),
        l=5 * one,
        v_m=np.array([[10.0, 5.0]]),
        radius=np.array([[5.0, 10.0]]),
        b=0 * one,
        v_b=0 * one,
        period=np.ones((1, 2), dtype=np.int64),
        phase=np.zeros((1, 2), dtype=np.int64),
        delay=np.ones((1, 2), dtype=np.int64),
        theta=0 * one,
        tau_dm=0.02 * one,
        theta_m=0 * one,
        behaviour=np.array([STRAIGHT]),
        noise=np.array([1]),
        R=np.array([[R, R]]),
        r_s=np.array([float(cert.r_s)]),
        h=0.02,
        duration=25.0,
        seed=0,
    )
    return enc.with_radius_scale(fraction)


def test_certified_head_on_is_collision_free_and_zero_radius_collides() -> None:
    safe = fly(_head_on(1.0))
    assert safe.premise[0]
    assert safe.min_true[0] > 0
    assert safe.min_e[0] > -0.05  # the ZOH controller keeps ||e_o|| on the sphere to within a step
    hit = fly(_head_on(0.0))  # R = r_o: the controller reacts inside the collision distance
    assert hit.min_true[0] < 0
    assert 5.0 < hit.t_collision[0] < 12.0


def test_certified_lossless_encounters_have_no_collision() -> None:
    enc = sample_encounters("certified", 50, 11, duration=30.0)
    out = fly(replace(enc, theta=np.zeros_like(enc.theta)))
    ok = out.premise
    assert ok.sum() >= 45
    assert np.all(out.min_true[ok] >= 0)


def test_certified_collisions_only_with_loss_streaks_beyond_the_budget() -> None:
    enc = sample_encounters("certified", 50, 11, duration=30.0)
    out = fly(enc)
    allowed = enc.tau_dm[:, 1] + enc.theta_m[:, 1] * enc.T_s[:, 1] / (1 - enc.theta_m[:, 1])
    collided = out.premise & (out.min_true < 0)
    assert np.all(out.max_age[collided] > allowed[collided])


@pytest.mark.slow
def test_violated_condition_iii_produces_collisions() -> None:
    enc = sample_encounters("violated", 50, 11, duration=30.0)
    out = fly(enc)
    assert (out.premise & (out.min_true < 0)).sum() >= 3


def test_sampled_bounds_hold() -> None:
    enc = sample_encounters("certified", 200, 5)
    assert np.all(enc.theta <= enc.theta_m)
    assert np.all((enc.delay + enc.period - 1) * enc.h <= enc.tau_dm + 1e-9)
    assert np.all(enc.v_b <= 0.25 * enc.v_m[:, :1] + 1e-12)
    budget = enc.v_m[:, 0] - enc.v_b[:, 0] - enc.v_b[:, 1]
    rate = filtered_rate_bound(enc.v_m[:, 1], enc.l[:, 1], enc.l[:, 0])  # a pursuing UAV's bound
    v_o = np.where(enc.behaviour == STRAIGHT, enc.v_m[:, 1], rate)
    assert np.all(v_o <= budget * (1 + 1e-12))


def test_unknown_arm_is_refused() -> None:
    with pytest.raises(DomainError):
        sample_encounters("bogus", 10, 0)


def test_smallest_safe_fraction() -> None:
    fractions = (1.0, 0.5, 0.0)
    collided = np.array(
        [
            [False, False, True, False],  # f = 1
            [False, True, False, False],  # f = 0.5
            [True, False, False, False],  # f = 0
        ]
    )
    out = smallest_safe_fraction(collided, fractions)
    np.testing.assert_array_equal(out[[0, 1, 3]], [0.5, 1.0, 0.0])
    assert np.isnan(out[2])


def test_batch_flyer_matches_sim_agents_engine() -> None:
    """Without noise and loss (nothing random), the batched flyer is sim_agents' engine, to the last bit."""
    enc = sample_encounters("certified", 30, 3, duration=15.0)
    zero = np.zeros_like(enc.b)
    enc = replace(enc, theta=zero, b=zero, v_b=zero, noise=np.ones_like(enc.noise))
    idx = np.flatnonzero(enc.behaviour == STRAIGHT)[:3]
    R = enc.R.copy()
    expected = {}
    for m in idx:
        res = Engine(encounter_scenario(enc, int(m))).run()
        p = res.pair("own", "obs")
        R[m, 0] = res.pairs.r_s_plus_r_o[p]  # the engine certifies the noiseless inputs itself
        expected[m] = (res.margin_true([p]).min(), np.nanmin(res.margin_e_o([p])))
    out = fly(replace(enc, R=R))
    for m in idx:
        assert (out.min_true[m], out.min_e[m]) == expected[m]
