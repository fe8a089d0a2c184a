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
