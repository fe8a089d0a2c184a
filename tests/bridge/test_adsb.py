"""ADS-B bridge on real recorded messages, and on garbage.

Sources of the real messages (none ship inside the pyModeS 3.6.1 wheel):

- ``40621D`` even/odd TC 11 pair: the worked example of pyModeS's documentation and of
  J. Sun, *The 1090 Megahertz Riddle* (2nd ed., ch. "Airborne position"), whose global
  decoding gives lat 52.2572, lon 3.91937; pyModeS's own tests use the same pair.
- ``485020`` TC 19 subtype 1: the book's airborne-velocity example (159 kt, track 182.88 deg,
  -832 ft/min, GNSS minus baro +550 ft).
- ``A05F21`` TC 19 subtype 3 (airspeed/heading): same chapter.
- ``tests/bridge/data/pymodes_sample_adsb_head80.csv``: first 80 lines of pyModeS's
  ``tests/data/sample_data_adsb.csv`` (a real 2016 capture; see ``tests/bridge/data/README.md``).
"""

from __future__ import annotations

import math
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from utm.bridge.adsb import AdsbBridge, RawFrame, parse_line, vehicle_id_for
from utm.bridge.publish import StatePublisher
from utm.transport.bus import InMemoryBus
from utm.wire import decode_state

SAMPLE = Path(__file__).parent / "data" / "pymodes_sample_adsb_head80.csv"
EVEN, ODD = "8D40621D58C382D690C8AC2863A7", "8D40621D58C386435CC412692AD6"
VEL_GROUND = "8D485020994409940838175B284F"
VEL_AIR = "8DA05F219B06B6AF189400CBC33F"


def _bridge() -> tuple[AdsbBridge, StatePublisher, InMemoryBus]:
    bus = InMemoryBus()
    pub = StatePublisher(bus, airspace="test", operator_id="adsb")
    return AdsbBridge(pub, clock=lambda: 0.0), pub, bus


def test_line_formats() -> None:
    assert parse_line(f"*{EVEN};") == RawFrame(EVEN, None)
    assert parse_line(f"12.5 *{EVEN.lower()};") == RawFrame(EVEN, 12.5)
    assert parse_line(f'1457996400,"{EVEN}",40621D,11') == RawFrame(EVEN, 1457996400.0)
    for bad in ["", "*zz;", f"*{EVEN[:-1]};", f"nan *{EVEN};", f"-1 *{EVEN};", "1,2", f"x,{EVEN}"]:
        assert parse_line(bad) is None, bad
    assert vehicle_id_for("40621D") == "icao-40621d"


def test_cpr_pair_decodes_to_the_documented_position_but_baro_altitude_is_refused() -> None:
    """The book's pair resolves to (52.2572, 3.91937); its altitude is barometric and no TC 19 gives
    GNSS-minus-baro for 40621D, so no state is published: refused as ``altitude_baro_only``."""
    bridge, pub, _ = _bridge()
    # pyModeS locks an aircraft after three consistent global decodes (bootstrap); replay the pair.
    for i in range(4):
        bridge.feed(RawFrame(EVEN, 100.0 + 2 * i))
        bridge.feed(RawFrame(ODD, 101.0 + 2 * i))
    assert pub.published == 0
    assert pub.dropped["no_position"] >= 4
    assert pub.dropped["altitude_baro_only"] >= 1
    # the decode itself is the documented one
    r = bridge.decoder.decode(EVEN, timestamp=110.0)
    assert math.isclose(r["latitude"], 52.2572, abs_tol=1e-4)
    assert math.isclose(r["longitude"], 3.91937, abs_tol=1e-4)


def test_airspeed_is_not_taken_for_ground_velocity() -> None:
    bridge, pub, _ = _bridge()
    bridge.feed(RawFrame(VEL_AIR, 1.0))
    bridge.feed(RawFrame(VEL_GROUND, 1.0))
    assert pub.summary().counters["velocity_airspeed_only"] == 1
    tr = bridge._tracks["485020"]
    assert tr.velocity is not None
    _, ve, vn, vu = tr.velocity
    assert math.isclose(math.hypot(ve, vn), 159 * 1852 / 3600, rel_tol=1e-9)
    assert math.isclose(math.degrees(math.atan2(ve, vn)) % 360, 182.88, abs_tol=0.01)
    assert math.isclose(vu, -832 * 0.3048 / 60, rel_tol=1e-9)
    assert tr.geo_minus_baro is not None and math.isclose(tr.geo_minus_baro[1], 550 * 0.3048)


def test_recorded_flight_is_published_with_hae_altitude_and_seq() -> None:
    bridge, pub, bus = _bridge()
    sub = bus.subscribe("utm/v2/**")
    lines = SAMPLE.read_text().splitlines()
    for line in lines:
        bridge.feed_line(line)
    got = [decode_state(r.payload) for r in sub.drain()]
    assert len(got) >= 20
    assert {s.vehicle_id for s in got} == {"icao-406b90"}
    assert [s.seq for s in got] == list(range(len(got)))
    for s in got:  # a cruising airliner over western Germany, 2016-03-14
        assert 51.0 < s.lat < 51.3 and 6.9 < s.lon < 7.3
        assert 10_500 < s.alt < 11_500  # HAE: FL~360 + GNSS-minus-baro
        assert 200 < math.hypot(s.v_east, s.v_north) < 300
        assert 1457996400e9 <= s.send_time_ns <= 1457996500e9
    assert sum(pub.dropped.values()) == pub.dropped.get("no_position", 0)  # only the CPR bootstrap


def test_time_backwards_and_jumps_are_dropped() -> None:
    bridge, pub, _bus = _bridge()
    lines = SAMPLE.read_text().splitlines()
    for line in lines:
        bridge.feed_line(line)
    n = pub.published
    t_last = bridge._tracks["406B90"].last_t
    assert t_last is not None
    bridge.feed(RawFrame(lines[-1].split(",")[1].strip('"'), t_last - 5.0))
    assert pub.dropped["time_backwards"] == 1
    # the same position, claimed to be 1 s later but moved: reuse the track with a far fix
    tr = bridge._tracks["406B90"]
    assert tr.last_fix is not None
    tr.last_fix = (tr.last_fix[0], tr.last_fix[1] + 1.0, tr.last_fix[2])  # 111 km away a moment ago
    for line in lines[-10:]:
        fr = parse_line(line)
        assert fr is not None and fr.t is not None
        bridge.feed(RawFrame(fr.hex, t_last + 0.5))
    assert pub.dropped.get("implausible_jump", 0) >= 1
    assert pub.published == n


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.binary(max_size=40), st.sampled_from([EVEN, ODD, VEL_GROUND])), max_size=30))
def test_fuzz_garbage_never_crashes_never_publishes(chunks: list[bytes | str]) -> None:
    bridge, pub, bus = _bridge()
    sub = bus.subscribe("utm/v2/**")
    for c in chunks:
        text = c if isinstance(c, str) else c.decode("ascii", errors="replace")
        bridge.feed_line(text)
        if isinstance(c, bytes):
            bridge.feed_line("*" + c.hex() + ";")
            bridge.feed_line("*" + (c.hex() + "0" * 28)[:28] + ";")
    assert sub.drain() == []
    assert pub.published == 0


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 27), st.integers(0, 3), st.integers(0, 79))
def test_fuzz_bit_flips_in_real_messages_are_dropped_not_published(nibble: int, bit: int, row: int) -> None:
    """A flipped bit fails the CRC (or is caught downstream); it never becomes a state of its own."""
    lines = SAMPLE.read_text().splitlines()
    bridge, pub, _bus = _bridge()
    for line in lines[:row]:
        bridge.feed_line(line)
    before = pub.published
    fr = parse_line(lines[row])
    assert fr is not None
    h = list(fr.hex)
    h[nibble] = format(int(h[nibble], 16) ^ (1 << bit), "X")
    bridge.feed(RawFrame("".join(h), fr.t))
    assert pub.published == before
