"""What the monitor hands to its consumers: bounded feeds without per-item locking, samples with their send times."""

from __future__ import annotations

from utm.monitor.decode import decode_samples
from utm.monitor.hooks import FanOut, Feed
from utm.transport import Received
from utm.wire import StateBatch, VehicleState, encode, keys
from utm.wire.geodesy import EnuFrame

FRAME = EnuFrame(47.0, 8.0, 400.0)
AIR = "zrh"
T0 = 1_800_000_000_000_000_000


def _state(vid: str, send_ns: int) -> VehicleState:
    return VehicleState(vid, 1, send_ns, 47.0, 8.0, 420.0, 1.0, 0.0, 0.0)


def test_offer_many_keeps_order_and_counts_what_does_not_fit() -> None:
    feed: Feed[int] = Feed("f", capacity=5)
    assert feed.offer_many([1, 2, 3]) == 3
    assert feed.offer_many([4, 5, 6, 7]) == 2
    assert feed.dropped == 2 and len(feed) == 5
    assert feed.drain(max_items=2) == [1, 2]
    assert feed.drain() == [3, 4, 5]
    assert feed.drain() == [] and len(feed) == 0
    assert feed.offer_many([8]) == 1 and feed.drain() == [8]


def test_fan_out_gives_every_feed_the_items_it_has_room_for() -> None:
    fan: FanOut[int] = FanOut("k")
    big, small = fan.attach("big", capacity=10), fan.attach("small", capacity=2)
    fan.publish([1, 2, 3])
    assert big.drain() == [1, 2, 3] and big.dropped == 0
    assert small.drain() == [1, 2] and small.dropped == 1


def test_each_sample_keeps_the_send_time_the_decoder_read() -> None:
    samples = [
        Received(keys.state_key(AIR, "op", "a"), encode(_state("a", T0 + 1)), T0 + 10),
        Received(
            keys.batch_key(AIR, "op", "gw"),
            encode(StateBatch("gw", [_state("b", T0 + 2), _state("c", T0 + 3)])),
            T0 + 11,
        ),
        Received(keys.state_key(AIR, "op", "a"), b"not json", T0 + 12),  # refused
        Received(keys.state_key(AIR, "op", "x"), encode(_state("a", T0 + 4)), T0 + 13),  # key mismatch: refused
        Received("utm/v2/zrh/bogus", encode(_state("a", T0 + 5)), T0 + 14),  # bad key: refused
        Received(keys.state_key(AIR, "op", "d"), encode(_state("d", T0 + 6)), T0 + 15),
    ]
    decoded = decode_samples(samples, FRAME)
    assert decoded.sample_send_ns == [T0 + 1, T0 + 2, None, None, None, T0 + 6]
    assert len(decoded.rejections) == 3
    assert sorted(decoded.observations.send_ns.tolist()) == [T0 + 1, T0 + 2, T0 + 3, T0 + 6]
