"""Real Zenoh peer sessions on 127.0.0.1 in one process: delivery, congestion control, and closing."""

from __future__ import annotations

import time

import pytest
import zenoh

from tests.transport.loopback import free_port
from utm.transport import Delivery, ZenohBus, ZenohPublisher, build_config, open_session, wait_for_subscribers
from utm.wire import StateBatch, VehicleState, decode_batch, decode_state, encode, keys

pytestmark = pytest.mark.integration


def wait_for(sub: object, n: int, timeout: float = 10.0) -> list[object]:
    got: list[object] = []
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        item = sub.get(0.05)  # type: ignore[attr-defined]
        if item is not None:
            got.append(item)
    return got


def test_states_and_batches_cross_two_peer_sessions() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        open_session(build_config(listen=[endpoint])) as a,
        open_session(build_config(connect=[endpoint])) as b,
    ):
        rx = ZenohBus(b)
        states, batches = rx.subscribe(keys.states_all("lo")), rx.subscribe(keys.batches_all("lo"))
        tx = ZenohBus(a)
        pub = tx.publisher(keys.state_key("lo", "op", "uav-1"))
        bpub = tx.publisher(keys.batch_key("lo", "op", "fleet"))
        s = [VehicleState("uav-1", i, time.time_ns(), 47.0, 8.0, 500.0, 1.0, 0.0, 0.0) for i in range(200)]
        # Each subscription's interest reaches the publisher's session on its own: wait for both.
        assert wait_for_subscribers(pub, timeout=10) and wait_for_subscribers(bpub, timeout=10)
        before = time.time_ns()
        for msg in s:
            pub.put(encode(msg))
        bpub.put(encode(StateBatch(fleet="fleet", states=s[:10])))
        got = wait_for(states, 200)
        got_b = wait_for(batches, 1)
        assert [decode_state(r.payload).seq for r in got] == list(range(200))  # type: ignore[attr-defined]
        assert all(r.received_at_ns >= before for r in got)  # type: ignore[attr-defined]
        assert decode_batch(got_b[0].payload).states == s[:10]  # type: ignore[attr-defined]
        assert states.dropped == 0
        for p in (pub, bpub):
            p.close()
        states.close()
        batches.close()
    assert a.is_closed() and b.is_closed()


def test_congestion_control_follows_delivery() -> None:
    with open_session(build_config(listen=[f"tcp/127.0.0.1:{free_port()}"])) as session:
        monitored = ZenohPublisher(session, keys.state_key("lo", "op", "a"), Delivery.MONITORED)
        display = ZenohPublisher(session, keys.truth_key("lo", "op", "a"), Delivery.DISPLAY)
        assert monitored.congestion_control == zenoh.CongestionControl.BLOCK
        assert display.congestion_control == zenoh.CongestionControl.DROP
        assert not monitored.has_subscribers()
        assert not wait_for_subscribers(monitored, timeout=0.05)
        monitored.close()
        display.close()


def test_slow_consumer_gets_counted_drops_not_a_stalled_session() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        open_session(build_config(listen=[endpoint])) as a,
        open_session(build_config(connect=[endpoint])) as b,
    ):
        small = ZenohBus(b).subscribe(keys.states_all("lo"), capacity=10)
        big = ZenohBus(b).subscribe(keys.states_all("lo"))
        pub = ZenohBus(a).publisher(keys.state_key("lo", "op", "a"))
        assert wait_for_subscribers(pub, timeout=10)
        for i in range(100):
            pub.put(b"%d" % i)
        assert len(wait_for(big, 100)) == 100  # the other subscriber of the session kept flowing
        deadline = time.monotonic() + 10
        while len(small.samples) + small.dropped < 100 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(small.drain()) == 10
        assert small.dropped == 90
        pub.close()
        small.close()
        big.close()


def test_session_is_closed_when_the_block_raises() -> None:
    with pytest.raises(RuntimeError), open_session(build_config()) as session:
        ZenohBus(session).subscribe(keys.states_all("lo"))
        raise RuntimeError("boom")
    assert session.is_closed()


def test_an_attachment_reaches_plain_and_history_subscribers_on_plain_and_cached_publishers() -> None:
    """A monitor worker puts its id as the attachment of its alerts (the ledger of open conflicts reads it)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        open_session(build_config(listen=[endpoint])) as a,
        open_session(build_config(connect=[endpoint])) as b,
    ):
        rx = ZenohBus(b)
        plain, history = rx.subscribe(keys.alerts_all("lo")), rx.subscribe(keys.alerts_all("lo"), history=True)
        tx = ZenohBus(a)
        pubs = [tx.publisher(keys.alert_key("lo", "op", "own", f"o{c}"), cache=c) for c in (0, 4)]
        assert wait_for_subscribers(pubs[0], timeout=10)
        time.sleep(0.3)  # the advanced subscriber's discovery of the cached publisher (no matching status)
        for p in pubs:
            p.put(b"{}", b"w7")
        pubs[0].put(b"{}")
        for sub in (plain, history):
            got = wait_for(sub, 3)
            assert sorted((r.key.rsplit("/", 1)[-1], r.attachment or b"-") for r in got) == [  # type: ignore[attr-defined]
                ("o0", b"-"),
                ("o0", b"w7"),
                ("o4", b"w7"),
            ]
        for p in pubs:
            p.close()
