"""ADS-B bridge on real recorded messages, and on garbage.

Sources of the real messages (none ship inside the pyModeS 3.6.1 wheel):

- ``40621D`` even/odd TC 11 pair: the worked example of pyModeS's documentation and of
  J. Sun, *The 1090 Megahertz Riddle* (2nd ed., ch. "Airborne position"), whose global
  decoding gives lat 52.2572, lon 3.91937; pyModeS's own tests use the same pair.
- ``485020`` TC 19 subtype 1: the book's airborne-velocity example (159 kt, track 182.88 deg,
  -832 ft/min, GNSS minus baro +550 ft).
- ``A05F21`` TC 19 subtype 3 (airspeed/heading): same chapter.
- the real flight of ``traffic``'s samples (``rs1090/full_flight_short.jsonl``, MIT, read from the
  installed package; see ``tests/bridge/real_flight.py``), with rs1090's independent decoding of each frame.
"""

from __future__ import annotations

import functools
import math
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.bridge import real_flight
from utm.bridge.adsb import AdsbBridge, RawFrame, parse_line, vehicle_id_for
from utm.bridge.publish import StatePublisher
from utm.transport.bus import InMemoryBus
from utm.wire import decode_state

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
    jet1090 = f'{{"timestamp":1720248189.5,"frame":"{EVEN.lower()}","df":"17"}}'
    assert parse_line(jet1090) == RawFrame(EVEN, 1720248189.5)
    bad_json = ['{"timestamp":1,"frame":"zz"}', f'{{"timestamp":"1","frame":"{EVEN}"}}', "{", "[1]", '{"t":true}']
    for bad in ["", "*zz;", f"*{EVEN[:-1]};", f"nan *{EVEN};", f"-1 *{EVEN};", "1,2", f"x,{EVEN}", *bad_json]:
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


def test_real_flight_agrees_with_rs1090_and_is_published_with_hae_altitude_and_seq() -> None:
    """Five minutes of the real CDG-Toulouse climb-out: every published state sits exactly where rs1090 (an
    independent decoder) put the same frame; altitude is baro + the aircraft's own GNSS-minus-baro; seq is
    consecutive; only the CPR bootstrap is dropped; every non-ADS-B frame (DF 0/4/5/16/20/21) is counted."""
    bridge, pub, bus = _bridge()
    sub = bus.subscribe("utm/v2/**")
    frames = real_flight.window(300.0)
    geo_minus_baro_ft: set[float] = set()
    velocity: dict[str, float] | None = None
    checked = 0
    for r in frames:
        if r.get("bds") == "09":  # rs1090's view of the last TC 19 (each figure kept until the next known one)
            # rs1090 gives no GNSS-minus-baro for the coded value 1, which DO-260B and pyModeS read as 0 ft
            gmb = r.get("geo_minus_baro")
            geo_minus_baro_ft = {gmb} if gmb is not None else geo_minus_baro_ft | {0.0}
            if r.get("groundspeed") is not None and r.get("vertical_rate") is not None:
                velocity = r
        state = bridge.feed(RawFrame(r["frame"].upper(), r["timestamp"]))
        if state is None:
            continue
        assert r.get("bds") == "05" and geo_minus_baro_ft and velocity is not None
        assert state.vehicle_id == "icao-393322"
        assert state.send_time_ns == round(r["timestamp"] * 1e9)
        assert math.isclose(state.lat, r["latitude"], abs_tol=1e-6)
        assert math.isclose(state.lon, r["longitude"], abs_tol=1e-6)
        assert any(math.isclose(state.alt, (r["altitude"] + d) * 0.3048, abs_tol=1e-6) for d in geo_minus_baro_ft)
        # pyModeS truncates ground speed to whole knots, rs1090 does not
        speed_kt = math.hypot(state.v_east, state.v_north) * 3600 / 1852
        assert math.isclose(speed_kt, velocity["groundspeed"], abs_tol=1.0)
        assert math.isclose(math.degrees(math.atan2(state.v_east, state.v_north)) % 360, velocity["track"], abs_tol=0.1)
        assert math.isclose(state.v_up, velocity["vertical_rate"] * 0.3048 / 60, abs_tol=0.01)
        assert state.speed_accuracy == ("SAUnknown", "SA10mps", "SA3mps", "SA1mps", "SA03mps")[velocity["NACv"]]
        checked += 1
    got = [decode_state(r.payload) for r in sub.drain()]
    assert checked == len(got) >= 400
    assert [s.seq for s in got] == list(range(len(got)))
    assert min(s.lat for s in got) > 48.9 and max(s.lat for s in got) < 49.2  # leaving CDG
    assert 0 < min(s.alt for s in got) < 500 < 3000 < max(s.alt for s in got)  # climbing out
    assert sum(pub.dropped.values()) == pub.dropped["no_position"] <= 20  # only the CPR bootstrap
    assert pub.summary().counters["not_adsb"] == sum(1 for r in frames if r["df"] not in ("17", "18"))


def test_json_lines_of_the_recording_are_read_as_is() -> None:
    """The recording's own lines (jet1090/rs1090 JSON) and the same frames as time-stamped AVR give the same states."""
    frames = real_flight.window(60.0)
    lines = real_flight.json_lines(frames)
    b1, pub1, bus1 = _bridge()
    b2, _, bus2 = _bridge()
    s1, s2 = bus1.subscribe("utm/v2/**"), bus2.subscribe("utm/v2/**")
    for line in lines:
        b1.feed_line(line)
    for line in real_flight.avr_lines(frames):
        b2.feed_line(line)
    got1, got2 = [r.payload for r in s1.drain()], [r.payload for r in s2.drain()]
    assert len(got1) >= 50 and got1 == got2
    assert "malformed_line" not in pub1.dropped


def test_time_backwards_and_jumps_are_dropped() -> None:
    bridge, pub, _bus = _bridge()
    frames = real_flight.window(120.0)
    for r in frames:
        bridge.feed(RawFrame(r["frame"].upper(), r["timestamp"]))
    n = pub.published
    assert n >= 100
    tr = bridge._tracks[real_flight.ICAO]
    t_last = tr.last_t
    assert t_last is not None
    positions = [r for r in frames if r.get("bds") == "05"]
    bridge.feed(RawFrame(positions[-1]["frame"].upper(), t_last - 5.0))
    assert pub.dropped["time_backwards"] == 1
    # the same positions, claimed to be moments later, but the last fix moved 111 km away
    assert tr.last_fix is not None
    tr.last_fix = (tr.last_fix[0], tr.last_fix[1] + 1.0, tr.last_fix[2])
    for r in [r for r in frames if r.get("bds") in ("05", "09")][-20:]:
        bridge.feed(RawFrame(r["frame"].upper(), t_last + 0.5))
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


@functools.cache
def _adsb_frames() -> list[dict[str, Any]]:
    return [r for r in real_flight.window(60.0, after_takeoff_s=30.0) if r["df"] == "17"]


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 27), st.integers(0, 3), st.integers(0, 10**6))
def test_fuzz_bit_flips_in_real_messages_are_dropped_not_published(nibble: int, bit: int, pick: int) -> None:
    """A flipped bit in a real ADS-B frame fails the CRC (or is caught downstream): never a state of its own,
    and the good frames that follow it still are."""
    frames = _adsb_frames()
    row = pick % (len(frames) - 40)  # leaves 40 good frames (about 20 positions) after the flipped one
    bridge, pub, _bus = _bridge()
    for r in frames[:row]:
        bridge.feed(RawFrame(r["frame"].upper(), r["timestamp"]))
    before = pub.published
    r = frames[row]
    h = list(r["frame"].upper())
    h[nibble] = format(int(h[nibble], 16) ^ (1 << bit), "X")
    assert bridge.feed(RawFrame("".join(h), r["timestamp"])) is None
    assert pub.published == before
    for r in frames[row:]:
        bridge.feed(RawFrame(r["frame"].upper(), r["timestamp"]))
    assert pub.published > before
