"""The shared bridge publisher: keys, seq, batching, drops by reason (in-memory bus)."""

from __future__ import annotations

import msgspec

from utm.bridge.publish import INVALID_ID, INVALID_STATE, StatePublisher
from utm.transport.bus import InMemoryBus
from utm.wire import VehicleState, decode_batch, decode_state


def _state(vid: str = "icao-40621d", seq: int = 0, alt: float = 100.0) -> VehicleState:
    return VehicleState(
        vehicle_id=vid, seq=seq, send_time_ns=1, lat=47.0, lon=8.0, alt=alt, v_east=0.0, v_north=0.0, v_up=0.0
    )


def test_states_go_on_v2_state_keys_and_bad_ones_are_counted() -> None:
    bus = InMemoryBus()
    sub = bus.subscribe("utm/v2/**")
    with StatePublisher(bus, airspace="zrh", operator_id="op1") as pub:
        assert pub.next_seq("a") == 0 and pub.next_seq("a") == 1 and pub.next_seq("b") == 0
        assert pub.publish(_state()) == _state()
        assert pub.publish(_state(vid="bad/id")) is None
        assert pub.publish(_state(alt=float("nan")), assign_seq=True) is None
        assert pub.publish(_state(alt=1e7)) is None
        put = pub.publish(_state(vid="icao-abcdef", seq=99), assign_seq=True)
        assert put is not None and put.seq == 0  # the refused NaN state took no seq
        pub.drop("crc", 3)
        pub.count("lines", 7)
    got = sub.drain()
    assert [r.key for r in got] == ["utm/v2/zrh/state/op1/icao-40621d", "utm/v2/zrh/state/op1/icao-abcdef"]
    assert decode_state(got[0].payload) == _state()
    assert decode_state(got[1].payload).seq == 0
    s = pub.summary()
    assert s.published == 2 and s.puts == 2 and s.vehicles == 2
    assert s.dropped == {INVALID_ID: 1, INVALID_STATE: 2, "crc": 3}
    assert s.counters == {"lines": 7}
    assert "crc=3" in s.text()


def test_batching_collects_states_into_one_batch_per_flush() -> None:
    bus = InMemoryBus()
    sub = bus.subscribe("utm/v2/**")
    with StatePublisher(bus, airspace="zrh", operator_id="op1", fleet="rx1", max_batch=3) as pub:
        for i in range(4):
            pub.publish(_state(seq=i))
        assert len(sub.drain()) == 1  # max_batch reached once
    rest = sub.drain()
    assert [r.key for r in rest] == ["utm/v2/zrh/batch/op1/rx1"]
    assert [s.seq for s in decode_batch(rest[0].payload).states] == [3]
    assert pub.summary().puts == 2 and pub.published == 4


def test_unknown_drop_reason_spelling_is_refused() -> None:
    pub = StatePublisher(InMemoryBus(), airspace="zrh", operator_id="op1")
    try:
        pub.drop("Bad Reason")
    except ValueError:
        pass
    else:  # pragma: no cover
        raise AssertionError("expected ValueError")
    assert msgspec.json.encode(pub.summary().dropped) == b"{}"


def test_tiled_states_go_on_their_tiles_v3_keys_and_batches_are_split_by_tile() -> None:
    from utm.wire.tiles import region_of, tile_of

    bus = InMemoryBus()
    sub = bus.subscribe("utm/**")
    far = msgspec.structs.replace(_state(seq=1), lat=47.1)  # another tile (and region) than 47.0, 8.0
    t0, t1 = tile_of(47.0, 8.0), tile_of(47.1, 8.0)
    assert t0 != t1
    with StatePublisher(bus, airspace="zrh", operator_id="op1", tiled=True) as pub:
        pub.publish(_state())
        pub.publish(far)
        assert pub.publish(msgspec.structs.replace(_state(), lat=float("nan"))) is None
    assert [r.key for r in sub.drain()] == [
        f"utm/v3/zrh/state/op1/{region_of(t0)}/{t0}/icao-40621d",
        f"utm/v3/zrh/state/op1/{region_of(t1)}/{t1}/icao-40621d",
    ]
    assert pub.dropped == {INVALID_STATE: 1}
    with StatePublisher(bus, airspace="zrh", operator_id="op1", fleet="rx1", tiled=True) as pub:
        for s in (_state(seq=0), far, _state(seq=2)):
            pub.publish(s)
    got = sub.drain()
    assert [r.key for r in got] == [
        f"utm/v3/zrh/batch/op1/{region_of(t0)}/{t0}/rx1",
        f"utm/v3/zrh/batch/op1/{region_of(t1)}/{t1}/rx1",
    ]
    assert [[s.seq for s in decode_batch(r.payload).states] for r in got] == [[0, 2], [1]]
    assert pub.summary().puts == 2 and pub.published == 3


def test_declared_publishers_are_bounded_least_recently_used_first() -> None:
    closed: list[str] = []

    class Bus(InMemoryBus):
        def publisher(self, key, delivery=None, *, cache=0):  # type: ignore[no-untyped-def]
            inner = super().publisher(key)

            class Pub:
                def put(self, payload: bytes, attachment: bytes | None = None) -> None:
                    inner.put(payload, attachment)

                def has_subscribers(self) -> bool:
                    return True

                def close(self) -> None:
                    closed.append(key)

            return Pub()

    with StatePublisher(Bus(), airspace="zrh", operator_id="op1", max_publishers=2) as pub:
        for vid in ("a", "b", "a", "c"):
            pub.publish(_state(vid=vid))
        assert closed == ["utm/v2/zrh/state/op1/b"]  # a was used again after b
    assert sorted(closed) == ["utm/v2/zrh/state/op1/a", "utm/v2/zrh/state/op1/b", "utm/v2/zrh/state/op1/c"]


def test_the_first_put_waits_for_a_subscriber_on_its_key() -> None:
    bus = InMemoryBus()
    with StatePublisher(bus, airspace="zrh", operator_id="op1", tiled=True, wait_subscribers_s=0.2) as pub:
        import time

        t = time.monotonic()
        pub.publish(_state())  # nobody listens: waits the whole 0.2 s, then puts
        assert time.monotonic() - t >= 0.2
        t = time.monotonic()
        pub.publish(_state(seq=1))  # only the first put waits
        assert time.monotonic() - t < 0.1
