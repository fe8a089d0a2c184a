"""Broadcast link: schedule, loss (binomial CI, defaults bit for bit), jittered delay line, hold-newest (Remark 2)."""

import hashlib

import numpy as np
import pytest
from scipy.stats import binomtest

from sim_agents.link import BroadcastLink, Packets
from sim_agents.loss import GilbertElliottLoss
from utm.core import run_probability_gilbert_elliott
from utm.errors import DomainError

TICK = 10_000_000  # 10 ms


def _link(theta, delay_ns, period=1, phase=0, seed=0, n=1):
    return BroadcastLink(
        period_ticks=[period] * n,
        phase_ticks=[phase] * n,
        delay_ns=[delay_ns] * n,
        theta=[theta] * n,
        tick_ns=TICK,
        rng=np.random.default_rng(seed),
    )


def _fly(link, steps, at=None):
    """Run ``steps`` steps broadcasting p = step number; ``at`` collects the step each packet is delivered at."""
    sent, delivered, held = [], [], []
    for k in range(steps):
        p = np.full((link.n, 3), float(k))
        sent.append(link.send(k, p, -p))
        got = link.deliver(k)
        delivered.append(got)
        if at is not None:
            at.extend([k] * len(got))
        held.append(link.held_p[:, 0].copy())
    return Packets.concatenate(sent), Packets.concatenate(delivered), np.array(held)


@pytest.mark.parametrize("theta", [0.0, 0.1, 0.2, 0.5])
def test_loss_rate_matches_theta_within_the_binomial_ci(theta):
    sent, delivered, _ = _fly(_link(theta, 3 * TICK, seed=int(theta * 100)), 5000)
    n_lost = int(sent.lost.sum())
    ci = binomtest(n_lost, len(sent)).proportion_ci(confidence_level=0.999)
    assert ci.low <= theta <= ci.high
    # The receiver-side measure, from sequence gaps, agrees exactly with the draws.
    assert len(delivered) == len(sent) - n_lost - int((~sent.lost[-3:]).sum())  # last 3 still in flight


def test_every_received_packet_arrives_exactly_tau_d_late_and_is_visible_then():
    tau = 25_000_000  # 2.5 steps: not a multiple of the step
    at: list[int] = []
    _sent, delivered, _ = _fly(_link(0.1, tau, seed=3), 2000, at)
    assert np.all(delivered.arrival_ns - delivered.send_ns == tau)
    np.testing.assert_array_equal(delivered.p_hat[:, 0], delivered.send_ns // TICK)  # the content sent then
    # Visible at the first step at or after arrival: ceil(2.5) = 3 steps after sending.
    np.testing.assert_array_equal(np.array(at) - delivered.send_ns // TICK, 3)
    assert np.all(np.array(at) * TICK >= delivered.arrival_ns)


def test_hold_last_value_and_lost_packets():
    link = _link(0.3, 2 * TICK, seed=5)
    sent, delivered, held = _fly(link, 3000)
    # At step k the held value is the newest delivered packet with visible step <= k.
    visible = delivered.send_ns // TICK + 2
    for k in range(0, 3000, 7):
        newest = delivered.p_hat[visible <= k, 0]
        expected = newest[-1] if newest.size else np.nan
        np.testing.assert_equal(held[k, 0], expected)
    # Sequence numbers count every send, lost ones included, so gaps are losses.
    np.testing.assert_array_equal(sent.seq, np.arange(len(sent)))
    gaps = np.diff(delivered.seq) - 1
    assert gaps.sum() == int(sent.lost[: delivered.seq[-1] + 1].sum())


def test_loss_one_never_delivers():
    _, delivered, held = _fly(_link(1.0, TICK), 200)
    assert len(delivered) == 0 and np.isnan(held).all()


def test_period_and_phase():
    link = _link(0.0, 0, period=10, phase=3)
    sent, _, _ = _fly(link, 100)
    np.testing.assert_array_equal(sent.send_ns // TICK, np.arange(3, 100, 10))


def test_one_realisation_shared_by_all_receivers_is_reproducible():
    a, _, _ = _fly(_link(0.2, TICK, seed=9, n=5), 500)
    b, _, _ = _fly(_link(0.2, TICK, seed=9, n=5), 500)
    c, _, _ = _fly(_link(0.2, TICK, seed=10, n=5), 500)
    assert a.to_bytes() == b.to_bytes()
    assert not np.array_equal(a.lost, c.lost)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"theta": [1.5]}, "theta"),
        ({"period_ticks": [0]}, "T_s"),
        ({"phase_ticks": [4]}, "phase"),
        ({"delay_ns": [-1]}, "tau_d"),
        ({"theta": [0.1, 0.2]}, "theta"),
    ],
)
def test_bad_parameters_are_refused(kwargs, field):
    args = {"period_ticks": [2], "phase_ticks": [0], "delay_ns": [0], "theta": [0.0], "tick_ns": TICK}
    args.update(kwargs)
    with pytest.raises(DomainError) as err:
        BroadcastLink(rng=np.random.default_rng(0), **args)
    assert err.value.field == field


def _mixed(**kwargs):
    """Four broadcasters with different periods, phases, delays (some not a multiple of the step) and losses."""
    return BroadcastLink(
        period_ticks=[1, 2, 3, 1],
        phase_ticks=[0, 1, 2, 0],
        delay_ns=[0, 25_000_000, 30_000_000, 7_000_000],
        theta=[0.1, 0.3, 0.5, 0.0],
        tick_ns=TICK,
        rng=np.random.default_rng(123),
        **kwargs,
    )


def _fly_mixed(link, k0=-5, k1=300):
    sent, got, held = [], [], []
    for k in range(k0, k1):
        p = np.full((4, 3), float(k))
        p[:, 1] = np.arange(4)
        sent.append(link.send(k, p, -p))
        got.append(link.deliver(k))
        held.append(link.held_send_ns.copy())
    return Packets.concatenate(sent), Packets.concatenate(got), np.array(held)


def test_defaults_reproduce_the_link_before_jitter_and_loss_models_bit_for_bit():
    # Recorded with the link of commit d305cba (one rng.random(k) < theta[idx] per send,
    # a delay line keyed by send step), run as _fly_mixed(_mixed()).
    sent, got, held = _fly_mixed(_mixed())
    lost = "".join("1" if x else "0" for x in sent.lost[:60])
    assert lost == "010010010000010000000100100000000001001010000011000010010010"
    assert hashlib.sha256(sent.to_bytes()).hexdigest() == (
        "8836b860a6fc85910fb5b2be3c7a2910cea2fda3067b9baf91497baf29044ecc"
    )
    assert hashlib.sha256(got.to_bytes()).hexdigest() == (
        "763b2342e1d81cef51711d5fea1c3cd778d6f1e91e168946312505667b24400a"
    )
    assert hashlib.sha256(held.tobytes()).hexdigest() == (
        "010a6fc062fef1fb695f01c73c9a1a1c944703b97c7c7496a92f7798a9872102"
    )


def test_jitter_does_not_change_the_loss_realisation():
    plain, _, _ = _fly_mixed(_mixed())
    jittered, _, _ = _fly_mixed(_mixed(jitter_ns=[40_000_000] * 4, jitter_rng=np.random.default_rng(5)))
    np.testing.assert_array_equal(plain.lost, jittered.lost)
    assert not np.array_equal(plain.arrival_ns, jittered.arrival_ns)


def _fly_jittered(steps=8000, seed=11):
    """Period 3 steps, delay 2.5 steps, jitter 7.3 steps: packets overtake each other often."""
    n = 6
    link = BroadcastLink(
        period_ticks=[3] * n,
        phase_ticks=[0, 1, 2, 0, 1, 2],
        delay_ns=[25_000_000] * n,
        theta=[0.0, 0.1, 0.3, 0.5, 0.2, 0.7],
        tick_ns=TICK,
        rng=np.random.default_rng(seed),
        jitter_ns=[73_000_000] * n,
        jitter_rng=np.random.default_rng(seed + 1),
    )
    tau_ns = 25_000_000 + 73_000_000
    sent, delivered, at = [], [], []
    prev_seq = link.held_seq.copy()
    for k in range(steps):
        p = np.full((n, 3), float(k))
        sent.append(link.send(k, p, -p))
        got = link.deliver(k)
        delivered.append(got)
        at.extend([k] * len(got))
        assert np.all(link.held_seq >= prev_seq)  # never backwards
        prev_seq = link.held_seq.copy()
        ok = link.received
        age = k * TICK - link.held_send_ns[ok]
        assert np.all(age < tau_ns + (link.run_max[ok] + 1) * 3 * TICK)
    return link, Packets.concatenate(sent), Packets.concatenate(delivered), np.array(at)


def test_jitter_delays_stay_within_the_bound_and_the_newest_packet_is_held():
    link, sent, delivered, at = _fly_jittered()
    d = sent.arrival_ns - sent.send_ns
    assert 25_000_000 <= d.min() < 26_000_000 and 97_000_000 < d.max() <= 98_000_000
    # Uniform over [tau_d, tau_d + jitter]: the mean within 5 standard errors.
    assert abs(d.mean() - 61_500_000) < 5 * 73_000_000 / np.sqrt(12 * d.size)
    # Delivered: visible at the first step at or after arrival, content as sent, exact delay.
    assert np.all(at * TICK >= delivered.arrival_ns) and np.all((at - 1) * TICK < delivered.arrival_ns)
    np.testing.assert_array_equal(delivered.p_hat[:, 0], delivered.send_ns // TICK)
    for j in range(link.n):
        seq = delivered.seq[delivered.sender == j]
        assert np.all(np.diff(seq) > 0)  # a late older packet never replaces a newer one
    # Packets did overtake: some received ones were never delivered because a newer one came first.
    overtaken = int((~sent.lost).sum()) - len(delivered)
    in_flight = int((~sent.lost & (sent.arrival_ns > (7999 * TICK))).sum())
    assert overtaken - in_flight > 100


def test_run_counters_follow_the_loss_draws():
    link, sent, _, _ = _fly_jittered(steps=3000)
    for j in range(link.n):
        lost = sent.lost[sent.sender == j]
        runs, best = 0, 0
        for x in lost:
            runs = runs + 1 if x else 0
            best = max(best, runs)
        assert (link.run_now[j], link.run_max[j]) == (runs, best)
    assert link.run_max[0] == 0 and link.run_max[5] > 3


def test_gilbert_elliott_link_runs_match_the_exact_probability():
    m, packets, n_run = 3000, 60, 4
    ge = (0.05, 0.3, 0.02, 0.8)
    link = BroadcastLink(
        period_ticks=[1] * m,
        phase_ticks=[0] * m,
        delay_ns=[0] * m,
        theta=[0.0] * m,
        tick_ns=TICK,
        rng=np.random.default_rng(4),
        loss=GilbertElliottLoss(*(np.full(m, x) for x in ge)),
    )
    p = np.zeros((m, 3))
    for k in range(packets):
        link.send(k, p, p)
        link.deliver(k)
    expected = run_probability_gilbert_elliott(*ge, packets, n_run)
    observed = float(np.mean(link.run_max > n_run))
    assert abs(observed - expected) < 5 * np.sqrt(expected * (1 - expected) / m)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"jitter_ns": [-1], "jitter_rng": np.random.default_rng(0)}, "jitter"),
        ({"jitter_ns": [5]}, "jitter"),
        ({"jitter_ns": [1, 2]}, "jitter"),
        ({"loss": GilbertElliottLoss([0.1] * 2, [0.1] * 2, [0.0] * 2, [1.0] * 2)}, "loss"),
    ],
)
def test_bad_jitter_or_loss_is_refused(kwargs, field):
    args = {"period_ticks": [2], "phase_ticks": [0], "delay_ns": [0], "theta": [0.0], "tick_ns": TICK}
    with pytest.raises(DomainError) as err:
        BroadcastLink(rng=np.random.default_rng(0), **args, **kwargs)
    assert err.value.field == field
