"""Broadcast link: schedule, Bernoulli loss (binomial CI), delay line and hold-last-value (Remark 2)."""

import numpy as np
import pytest
from scipy.stats import binomtest

from sim_agents.link import BroadcastLink, Packets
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
