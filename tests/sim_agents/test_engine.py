"""The engine flies the paper's scenarios: determinism, Theorem 1/2 checks, and the injected link statistics."""

import dataclasses as dc
import logging

import numpy as np
import pytest
from scipy.stats import binomtest

from sim_agents.engine import Engine
from sim_agents.link import Packets
from sim_agents.scenario import load_scenario, random_swarm
from sim_agents.spec import LinkSpec, NoiseSpec
from utm.errors import DomainError

log = logging.getLogger(__name__)


def _short(spec, duration):
    return dc.replace(spec, duration=duration)


def _with_noise(spec, model, **options):
    opts = tuple(sorted(options.items()))
    vs = tuple(dc.replace(v, noise=NoiseSpec(model, v.noise.b, v.noise.v_b, opts)) for v in spec.vehicles)
    return dc.replace(spec, vehicles=vs)


def test_same_seed_gives_identical_broadcasts_and_a_new_seed_does_not():
    spec = _short(load_scenario("paper_one_obstacle", case="C"), 3.0)
    one, two = Engine(spec).run(), Engine(spec).run()
    assert one.packets.to_bytes() == two.packets.to_bytes()
    assert one.p.tobytes() == two.p.tobytes() and one.pairs.e_o.tobytes() == two.pairs.e_o.tobytes()
    other = Engine(dc.replace(spec, seed=spec.seed + 1)).run()
    assert one.packets.to_bytes() != other.packets.to_bytes()


def test_filtered_position_follows_the_command_exactly():
    r = Engine(_short(load_scenario("paper_one_obstacle", case="B"), 10.0)).run()
    l = np.array([5.0, 5.0])[None, :, None]
    xi = r.p + r.v / l
    np.testing.assert_allclose(np.diff(xi, axis=0), r.v_c[:-1] * 0.01, rtol=0, atol=1e-10)
    assert np.all(np.linalg.norm(r.v_c, axis=2) <= 10.0 * (1 + 1e-12))


def test_receivers_hold_a_delayed_estimate_at_t0():
    spec = load_scenario("paper_one_obstacle", case="C")
    r = Engine(_short(spec, 0.5)).run()
    k = r.pair("uav", "obstacle")
    assert np.isfinite(r.pairs.e_o[0, k])
    assert r.packets.send_ns.min() < -2_000_000_000  # pre-history covers tau_d = 2 s


def test_the_controller_sees_only_received_estimates():
    """An obstacle whose every packet is lost is invisible: the UAV keeps hovering and is hit."""
    spec = _short(load_scenario("paper_one_obstacle", case="A"), 10.0)
    vs = tuple(
        dc.replace(v, link=LinkSpec(T_s=0.01, theta=1.0, theta_m=0.0)) if v.kind == "obstacle" else v
        for v in spec.vehicles
    )
    r = Engine(dc.replace(spec, vehicles=vs)).run()
    k = r.pair("uav", "obstacle")
    assert np.all(np.isnan(r.pairs.e_o[:, k]))
    np.testing.assert_allclose(r.p[:, 0], np.broadcast_to([0.0, 0.0, 100.0], r.p[:, 0].shape), atol=1e-12)
    assert r.first_time_below(r.margin_true([k])) is not None


def test_swarm_streams_without_recording():
    spec = random_swarm(400, ((0, 2000), (0, 2000), (50, 150)), 3, duration=2.0, T_s=0.2, step=0.1)
    eng = Engine(spec)
    assert not eng.dense
    sent = delivered = 0
    for out in eng.stream():
        if out.k >= 0:
            sent += len(out.sent)
            delivered += len(out.delivered)
    assert sent == 400 * 21 // 2 or abs(sent - 400 * 21 / 2) <= 400  # every vehicle every 2nd step
    assert 0.8 * sent < delivered <= sent
    with pytest.raises(DomainError):
        Engine(random_swarm(300, ((0, 10), (0, 10), (0, 10)), 1, duration=0.2)).run()


# -- the paper's simulations (about a second each) --------------------------------


@pytest.mark.slow
def test_case_a_design_phase_keeps_both_distances():
    r = Engine(load_scenario("paper_one_obstacle", case="A")).run()
    k = [r.pair("uav", "obstacle")]
    assert r.first_time_below(r.margin_e_o(k)) is None
    assert r.first_time_below(r.margin_true(k)) is None


@pytest.mark.slow
def test_case_b_estimated_and_true_distance_stay_above_their_radii():
    """Theorem 1 (iii) and Theorem 2: condition (iii) holds in case B."""
    r = Engine(load_scenario("paper_one_obstacle", case="B")).run()
    k = [r.pair("uav", "obstacle")]
    assert np.nanmin(r.margin_e_o(k)) >= 0
    assert r.margin_true(k).min() >= 0


@pytest.mark.slow
def test_case_c_first_violation_is_reported():
    """Condition (iii) fails in case C; the paper reports ||e_o|| < r_s + r_o at about 11.25 s."""
    r = Engine(load_scenario("paper_one_obstacle", case="C")).run()
    k = [r.pair("uav", "obstacle")]
    first = r.first_time_below(r.margin_e_o(k))
    log.info("case C: ||e_o|| first below r_s + r_o at %s s (paper: about 11.25 s)", first)
    assert first is not None
    assert 0.0 < first < 30.0


@pytest.mark.slow
@pytest.mark.parametrize(("case", "violates"), [("B", False), ("C", True)])
def test_worst_case_noise_breaks_exactly_where_condition_iii_fails(case, violates):
    """The swing adversary spends both noise ranges at full rate on the sphere: Theorem 1 (iii) is sharp here."""
    spec = _with_noise(load_scenario("paper_one_obstacle", case=case), "adversarial", mode="swing", trigger=2.0)
    r = Engine(spec).run()
    k = [r.pair("uav", "obstacle")]
    assert (r.first_time_below(r.margin_e_o(k)) is not None) is violates
    assert r.margin_true(k).min() >= 0  # Theorem 2's margin b + b_o still covers the true distance


@pytest.mark.slow
def test_packet_stream_matches_injected_delay_and_loss():
    """Measured from the delivered stream as a monitor would: delay from time stamps, loss from sequence gaps."""
    spec = load_scenario("paper_one_obstacle", case="C")
    eng = Engine(spec)
    delivered = Packets.concatenate([out.delivered for out in eng.stream() if len(out.delivered)])
    assert len(delivered) > 4000
    assert np.all(delivered.arrival_ns - delivered.send_ns == 2_000_000_000)
    for j in (0, 1):
        seq = np.sort(delivered.seq[delivered.sender == j])
        expected = int(seq[-1] - seq[0] + 1)
        lost = expected - seq.size
        ci = binomtest(lost, expected).proportion_ci(confidence_level=0.999)
        assert ci.low <= 0.20 <= ci.high, (j, lost, expected)


@pytest.mark.slow
def test_three_obstacles_case_b():
    r = Engine(load_scenario("paper_three_obstacles", case="B")).run()
    pairs = r.pairs_of("uav")
    assert pairs.size == 3
    assert np.nanmin(r.margin_e_o(pairs)) >= 0
    assert r.margin_true(pairs).min() >= 0


@pytest.mark.slow
def test_cooperative_keeps_e_o_without_condition_iii_and_everyone_arrives():
    """Remark 6, measured on the shipped seed: v_m = v_o,3 violates (iii), yet ||e_o|| >= r_s + r_o.

    Not a guarantee: seed 2 dips 0.59 m below r_s + r_o at 11.25 s (docs/scenarios.md); the
    assertions on e_o are a regression check of the shipped scenario, not of the paper's claim.
    """
    spec = load_scenario("paper_cooperative")
    r = Engine(spec).run()
    assert np.nanmin(r.margin_e_o(np.flatnonzero(r.pairs.avoided))) >= 0
    assert r.margin_true(np.arange(r.pairs.own.size)).min() >= 0
    goals = np.array([v.target for v in spec.vehicles])
    b = np.array([v.noise.b for v in spec.vehicles])
    assert np.all(np.linalg.norm(r.p[-1] - goals, axis=1) <= b + 0.5)
