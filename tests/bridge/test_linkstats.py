"""Link statistics measured at the bridge: source delay only where the source stamps, loss from its own seq."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.registry.data import T0
from utm.bridge.linkstats import LinkMeter
from utm.bridge.publish import StatePublisher
from utm.transport.bus import InMemoryBus
from utm.wire import VehicleState

S = 1_000_000_000
T0_NS = int(T0.timestamp()) * S


def _state(vid: str, send_ns: int) -> VehicleState:
    return VehicleState(
        vehicle_id=vid, seq=0, send_time_ns=send_ns, lat=47.4, lon=8.5, alt=500.0, v_east=1.0, v_north=0.0, v_up=0.0
    )


def test_source_stamped_states_give_delays_and_the_interval() -> None:
    meter = LinkMeter(window_s=10.0)
    # a source at 2 Hz whose packets reach the bridge 40..139 ms after their stamp
    for k in range(20):
        meter.observe_state("mav-1", T0_NS + k * S // 2, received_ns=T0_NS + k * S // 2 + (40 + 5 * k) * 1_000_000)
    r = meter.report("mav-1")
    assert r is not None
    assert (r.samples, r.source_timed, r.delay_basis) == (20, 20, "source_time")
    assert r.interval_mean_s == pytest.approx(0.5)
    assert r.delay_p50_s == pytest.approx(0.085)  # nearest rank: the 10th of 20 (40 + 5*9 ms)
    assert r.delay_max_s == pytest.approx(0.135) and r.delay_p99_s == r.delay_max_s
    assert r.loss_rate is None and r.loss_basis is None  # nothing numbered packets: not measurable, not 0


def test_without_source_stamps_no_delay_is_claimed_and_the_row_says_so() -> None:
    meter = LinkMeter()
    for k in range(5):
        meter.observe_state("icao-4b1a2c", T0_NS + k * S)
    r = meter.report("icao-4b1a2c")
    assert r is not None
    assert (r.delay_p50_s, r.delay_p99_s, r.delay_max_s, r.delay_basis) == (None, None, None, "receive_time")
    assert r.interval_mean_s == pytest.approx(1.0)


def test_the_window_slides_on_arrival_time() -> None:
    meter = LinkMeter(window_s=5.0)
    for k in range(10):
        meter.observe_state("a", T0_NS + k * S)
    r = meter.report("a")  # window ends at the latest arrival, 9 s: keeps 4..9
    assert r is not None and r.samples == 6
    assert meter.report("a", now_ns=T0_NS + 100 * S) is None
    assert meter.report("nobody") is None
    assert meter.reports(now_ns=T0_NS + 100 * S) == [] and not meter._vehicles  # silent vehicles are forgotten


def test_loss_counts_gaps_across_the_wrap_and_ignores_duplicates_and_late_packets() -> None:
    meter = LinkMeter()
    meter.observe_state("mav-1", T0_NS)
    seqs = [250, 251, 253, 254, 255, 0, 1, 1, 255, 4]  # 252, 2, 3 lost; a duplicate 1; a late 255
    for k, q in enumerate(seqs):
        meter.observe_packet("mav-1", q, arrival_ns=T0_NS + k * 1_000_000)
    r = meter.report("mav-1")
    assert r is not None and r.loss_basis == "source_seq"
    assert r.loss_rate == pytest.approx(3 / 11)  # numbers 250..260 unwrapped: 11 expected, 8 received
    with pytest.raises(ValueError):
        meter.observe_packet("mav-1", 256, arrival_ns=T0_NS)


@given(st.lists(st.booleans(), min_size=2, max_size=600), st.integers(min_value=0, max_value=255))
def test_loss_rate_is_the_fraction_of_numbers_missing(received: list[bool], start: int) -> None:
    if received.count(True) < 2:
        return
    first, last = received.index(True), len(received) - 1 - received[::-1].index(True)
    meter = LinkMeter(window_s=1e6)
    meter.observe_state("v", T0_NS)
    for k, got in enumerate(received):
        if got:
            meter.observe_packet("v", (start + k) % 256, arrival_ns=T0_NS + k)
    span = received[first : last + 1]
    # a run of more than 128 losses looks like a step back across the wrap: the meter cannot tell, by design
    longest = max((len(run) for run in "".join("x" if g else "." for g in span).split("x")), default=0)
    if longest >= 127:
        return
    r = meter.report("v")
    assert r is not None and r.loss_rate == pytest.approx(span.count(False) / len(span))


def test_the_publisher_feeds_the_meter_with_what_it_published_only() -> None:
    meter = LinkMeter()
    with StatePublisher(InMemoryBus(), airspace="zrh", operator_id="op1", link_meter=meter) as pub:
        pub.publish(_state("mav-1", T0_NS), assign_seq=True, received_ns=T0_NS + 30_000_000)
        pub.publish(_state("mav-1", T0_NS + S), assign_seq=True, received_ns=T0_NS + S + 50_000_000)
        pub.publish(_state("bad/id", T0_NS), assign_seq=True)  # refused: not measured
    (r,) = meter.reports()
    assert (r.vehicle_id, r.samples, r.delay_basis) == ("mav-1", 2, "source_time")
    assert r.delay_max_s == pytest.approx(0.05)
