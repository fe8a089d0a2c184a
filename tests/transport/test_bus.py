"""The Bus interface: the in-memory twin's matching and the bounded, never-blocking subscriber queue."""

from __future__ import annotations

import threading
import time

import pytest

from utm.transport import Delivery, InMemoryBus, Received, SampleQueue, delivery_for_kind, wait_for_subscribers
from utm.wire import keys


def test_in_memory_bus_matches_like_zenoh_and_stamps_receive_time() -> None:
    bus = InMemoryBus(clock_ns=lambda: 42)
    states = bus.subscribe(keys.states_all("zrh"))
    everything = bus.subscribe(keys.airspace_all("zrh"))
    bus.publisher(keys.state_key("zrh", "op", "a")).put(b"s")
    bus.publisher(keys.truth_key("zrh", "op", "a")).put(b"t")
    bus.publisher(keys.state_key("other", "op", "a")).put(b"x")
    assert states.drain() == [Received("utm/v2/zrh/state/op/a", b"s", 42)]
    assert [r.payload for r in everything.drain()] == [b"s", b"t"]


def test_closed_subscription_receives_nothing() -> None:
    bus = InMemoryBus()
    with bus.subscribe(keys.states_all("zrh")) as sub:
        pass
    bus.publisher(keys.state_key("zrh", "op", "a")).put(b"s")
    assert sub.drain() == []
    sub.close()  # idempotent


def test_full_queue_refuses_and_counts_instead_of_blocking() -> None:
    q = SampleQueue(capacity=3)
    results = [q.offer(Received("k", bytes([i]), i)) for i in range(5)]
    assert results == [True, True, True, False, False]
    assert q.dropped == 2
    assert [r.payload for r in q.drain()] == [b"\x00", b"\x01", b"\x02"]  # oldest kept: no reordering
    assert len(q) == 0


def test_get_waits_for_a_producer_thread_and_times_out() -> None:
    q = SampleQueue(capacity=10)
    assert q.get(timeout=0.01) is None
    threading.Timer(0.05, q.offer, args=(Received("k", b"p", 1),)).start()
    t0 = time.monotonic()
    item = q.get(timeout=5.0)
    assert item is not None and item.payload == b"p"
    assert time.monotonic() - t0 < 5.0


def test_drain_respects_max_items() -> None:
    q = SampleQueue(capacity=10)
    for i in range(6):
        q.offer(Received("k", b"", i))
    assert [r.received_at_ns for r in q.drain(4)] == [0, 1, 2, 3]
    assert len(q) == 2


def test_capacity_must_be_positive() -> None:
    with pytest.raises(ValueError):
        SampleQueue(capacity=0)


def test_only_truth_defaults_to_display_delivery() -> None:
    assert {k: delivery_for_kind(k) for k in keys.KINDS} == {
        "state": Delivery.MONITORED,
        "batch": Delivery.MONITORED,
        "alerts": Delivery.MONITORED,
        "links": Delivery.MONITORED,
        "truth": Delivery.DISPLAY,
    }


def test_in_memory_publisher_knows_its_subscribers() -> None:
    bus = InMemoryBus()
    pub = bus.publisher(keys.state_key("zrh", "op", "a"))
    assert not pub.has_subscribers()
    assert not wait_for_subscribers(pub, timeout=0.0)
    with bus.subscribe(keys.airspace_all("zrh")):
        assert wait_for_subscribers(pub, timeout=0.0)
    assert not pub.has_subscribers()
