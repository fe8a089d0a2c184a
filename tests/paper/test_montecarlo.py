"""Small Monte Carlo runs: the arms run, the judges see what they should, formula 1 fails where formula 2 holds."""

from dataclasses import replace

import numpy as np
import pytest

from sim_agents import Engine
from utm.core import RadiusInputs, certify, filtered_rate_bound
from utm.errors import DomainError
from utm.paper.batch import STRAIGHT, EncounterSet, fly
from utm.paper.crosscheck import encounter_scenario
from utm.paper.encounters import sample_encounters, with_age_aware, with_gilbert_elliott
from utm.paper.montecarlo import ARMS, run_study


def _head_on(fraction: float, *, T_s_own: float = 0.02, theta_own: float = 0.0) -> EncounterSet:
    """One hovering ownship, one straight obstacle aimed at it, no uncertainty (Table I case A)."""
    cert = certify(
        RadiusInputs(r_m=5, l=5, v_m=10, b=0, v_b=0, r_o=10, v_o=5, b_o=0, v_bo=0, T_s=0.02, tau_dm=0.02, theta_m=0)
    )
    R = (float(cert.r_s_plus_r_o) - 10.0) * fraction + 10.0
    one = np.ones((1, 2))
    return EncounterSet(
        p0=np.array([[[0.0, 0.0, 100.0], [60.0, 0.0, 100.0]]]),
        v0=np.array([[[0.0, 0.0, 0.0], [-5.0, 0.0, 0.0]]]),
        goal=np.array([[[0.0, 0.0, 100.0], [-60.0, 0.0, 100.0]]]),
        l=5 * one,
        v_m=np.array([[10.0, 5.0]]),
        radius=np.array([[5.0, 10.0]]),
        b=0 * one,
        v_b=0 * one,
        period=np.array([[round(T_s_own / 0.02), 1]]),
        phase=np.zeros((1, 2), dtype=np.int64),
        delay=np.ones((1, 2), dtype=np.int64),
        theta=np.array([[theta_own, 0.0]]),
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


def test_certified_head_on_is_collision_free_and_zero_radius_collides_with_an_alert_first() -> None:
    safe = fly(_head_on(1.0))
    assert safe.premise[0]
    assert safe.min_true[0] > 0
    assert safe.min_e[0] > -0.05  # the ZOH controller keeps ||e_o|| on the sphere to within a step
    hit = fly(_head_on(0.0))  # R = r_o: the controller reacts inside the collision distance
    assert hit.min_true[0] < 0
    assert 5.0 < hit.t_collision[0] < 12.0
    assert hit.t_alert[0] < hit.t_collision[0]  # Theorem A': the monitor alerts before contact


def test_monitor_judges_the_ownship_broadcast_as_received() -> None:
    """The ownship's own broadcast does not steer this flight; it only feeds the monitor."""
    base = fly(_head_on(1.0))
    slow = fly(_head_on(1.0, T_s_own=1.0))  # the monitor's ownship track is up to 1 s old
    deaf = fly(_head_on(1.0, theta_own=1.0))  # the monitor never holds the ownship's track
    assert slow.min_true[0] == base.min_true[0] and deaf.min_true[0] == base.min_true[0]
    assert slow.min_mon[0] < base.min_mon[0]  # older held ownship data: larger threshold (v_m a_own)
    assert deaf.t_alert[0] == 0.0  # nothing held: the monitor cannot clear the pair
    assert np.isnan(base.t_alert[0]) or base.t_alert[0] > 0


def test_formula1_collides_where_formula2_does_not_and_the_monitor_sees_every_collision() -> None:
    """Same draws at both designs: formula 1 collides under loss, formula 2 and Theorem C do not."""
    f1 = sample_encounters("certified", 120, 4, duration=20.0)
    out1 = fly(f1)
    col1 = out1.premise & (out1.min_true < 0)
    assert col1.sum() >= 1  # formula 1's gap (fails if its loss budget were a bound)
    assert np.all(out1.t_alert[col1] <= out1.t_collision[col1])  # none silent
    f2 = sample_encounters("certified", 120, 4, duration=20.0, design="formula2")
    out2 = fly(f2)
    within = out2.run_max <= f2.n_max[:, 0]
    assert np.all(out2.min_true[out2.premise & within] >= 0)  # Theorem B
    assert np.all(out2.max_age[within] < f2.a_max[within, 0] + 1e-9)  # the age bound behind it
    age = fly(with_age_aware(with_gilbert_elliott(f2)))
    assert np.all(age.min_true[age.premise] >= 0)  # Theorem C, whatever the runs


def test_every_arm_runs_and_reports() -> None:
    res = run_study(6, 3, duration=3.0)
    assert [a.arm for a in res.arms] == [s.name for s in ARMS]
    for a in res.arms:
        assert a.n_drawn == 6 and 0 <= a.n <= 6
        assert a.silent.k <= a.collisions.k
        assert set(res.per_encounter[a.arm]) >= {"min_true", "t_alert", "run_max"}
    assert res.arm("f1_lossless").run_over_expected is None
    assert res.as_dict()["encounters_per_arm"] == 6


def test_gilbert_elliott_keeps_the_mean_loss() -> None:
    enc = with_gilbert_elliott(sample_encounters("certified", 200, 5))
    assert enc.ge is not None
    p_gb, p_bg, lg, lb = np.moveaxis(enc.ge, -1, 0)
    pi_bad = p_gb / (p_gb + p_bg)
    np.testing.assert_allclose(pi_bad * lb + (1 - pi_bad) * lg, enc.theta, atol=1e-12)


def test_sampled_bounds_hold() -> None:
    enc = sample_encounters("certified", 200, 5)
    assert enc.jitter is not None
    assert np.all(enc.theta <= enc.theta_m)
    assert np.all((enc.delay + enc.jitter) * enc.h <= enc.tau_dm + 1e-9)  # transport delay only
    assert np.all(enc.v_b <= 0.25 * enc.v_m[:, :1] + 1e-12)
    budget = enc.v_m[:, 0] - enc.v_b[:, 0] - enc.v_b[:, 1]
    rate = filtered_rate_bound(enc.v_m[:, 1], enc.l[:, 1], enc.l[:, 0])  # a pursuing UAV's bound
    v_o = np.where(enc.behaviour == STRAIGHT, enc.v_m[:, 1], rate)
    assert np.all(v_o <= budget * (1 + 1e-12))
    f2 = sample_encounters("certified", 200, 5, design="formula2")
    np.testing.assert_array_equal(f2.theta, enc.theta)  # same draws, another radius
    assert np.all(f2.R >= enc.R)


@pytest.mark.slow
def test_violated_condition_iii_produces_collisions() -> None:
    enc = sample_encounters("violated", 50, 11, duration=30.0)
    out = fly(enc)
    assert (out.premise & (out.min_true < 0)).sum() >= 3


def test_unknown_arm_or_design_is_refused() -> None:
    with pytest.raises(DomainError):
        sample_encounters("bogus", 10, 0)
    with pytest.raises(DomainError):
        sample_encounters("certified", 10, 0, design="formula3")


def test_batch_flyer_matches_sim_agents_engine() -> None:
    """Without noise, loss and jitter (nothing random), the batched flyer is sim_agents' engine, to the last bit."""
    enc = sample_encounters("certified", 30, 3, duration=15.0)
    zero = np.zeros_like(enc.b)
    enc = replace(enc, theta=zero, b=zero, v_b=zero, noise=np.ones_like(enc.noise), jitter=None, R1=None)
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
