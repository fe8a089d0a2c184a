"""MAVLink bridge on ``.tlog`` files written with pymavlink's own encoder, into the in-memory bus."""

from __future__ import annotations

import os
import socket
import threading
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.bridge import mavlink_frames as mf
from utm.bridge.mavlink import open_source, run_bridge
from utm.bridge.publish import StatePublisher
from utm.transport.bus import InMemoryBus
from utm.wire import decode_state


def _bridge(path: Path, vehicle_ids: dict[int, str] | None = None, geoid=None):
    bus = InMemoryBus()
    sub = bus.subscribe("utm/v2/**", capacity=100_000)
    pub = StatePublisher(bus, airspace="zurich", operator_id="op-1")
    conn = open_source(str(path))
    try:
        run_bridge(conn, pub, threading.Event(), vehicle_ids=vehicle_ids, geoid=geoid)
    finally:
        conn.close()
        pub.close()
    received = sub.drain()
    return pub.summary(), [(r.key, decode_state(r.payload)) for r in received]


def test_fields_datum_velocity_accuracy_and_time(tmp_path):
    summary, got = _bridge(mf.write_tlog(tmp_path / "a.tlog", mf.flight(3)))
    assert summary.published == 3 and summary.dropped == {}
    key, s = got[0]
    assert key == "utm/v2/zurich/state/op-1/mav-7"
    assert s.vehicle_id == "mav-7" and [x.seq for _, x in got] == [0, 1, 2]
    assert s.lat == pytest.approx(47.3977) and s.lon == pytest.approx(8.5456)
    # MSL 500.1 m + the GPS's own geoid separation (548.0 - 500.0) = ellipsoid 548.1 m
    assert s.alt == pytest.approx(548.1)
    assert (s.v_north, s.v_east, s.v_up) == pytest.approx((1.5, -2.5, 0.3))  # NED cm/s -> ENU m/s
    # policy: 2.45 * 0.8 m = 1.96 m -> HA3m; 1.96 * 1.5 m = 2.94 m -> VA3m; 2.45 * 0.2 m/s -> SA1mps
    assert (s.accuracy_h, s.accuracy_v, s.speed_accuracy) == ("HA3m", "VA3m", "SA1mps")
    # SYSTEM_TIME maps time_boot_ms to UTC: boot 1000 ms = T0
    assert [x.send_time_ns for _, x in got] == [mf.T0_US * 1000 + i * 100_000_000 for i in range(3)]


def test_vehicle_id_mapping_and_receiver_time(tmp_path):
    summary, got = _bridge(mf.write_tlog(tmp_path / "a.tlog", mf.flight(2, with_time=False)), {7: "drone-a"})
    assert [s.vehicle_id for _, s in got] == ["drone-a", "drone-a"]
    assert got[1][1].send_time_ns == (mf.T0_US + 100_000) * 1000  # the tlog's receive stamp
    assert summary.counters["time_from_receiver"] == 2


@pytest.mark.parametrize(
    ("kw", "reason"),
    [({"alt_ellipsoid": 0}, "altitude_datum"), ({"fix": 2}, "no_fix")],
)
def test_refusals_are_counted_by_reason(tmp_path, kw, reason):
    summary, got = _bridge(mf.write_tlog(tmp_path / "a.tlog", mf.flight(4, **kw)))
    assert got == [] and summary.dropped == {reason: 4}


def test_link_meter_gets_loss_from_the_autopilots_frame_numbers_and_delay_from_its_clock(tmp_path):
    from utm.bridge.linkstats import LinkMeter

    frames = mf.flight(20)  # SYSTEM_TIME + 40 frames numbered 0..40 by the autopilot
    del frames[11:15]  # the link lost 4 frames (2 positions)
    frames = [(t + 3_000, buf) for t, buf in frames]  # received 3 ms after the vehicle's stamp
    path = mf.write_tlog(tmp_path / "lossy.tlog", frames)
    meter = LinkMeter()
    bus = InMemoryBus()
    with StatePublisher(bus, airspace="zurich", operator_id="op-1", link_meter=meter) as pub:
        conn = open_source(str(path))
        run_bridge(conn, pub, threading.Event())
        conn.close()
    report = meter.report("mav-7")
    assert report is not None and pub.published == 18
    assert report.loss_basis == "source_seq" and report.loss_rate == pytest.approx(4 / 41)
    assert report.delay_basis == "source_time" and report.delay_p50_s == pytest.approx(
        0.003, abs=1e-6
    )  # tlog stamps are float s


def test_msl_without_alt_ellipsoid_goes_through_egm96_or_is_refused_by_name(tmp_path):
    from utm.bridge.msl import load_geoid_or_error
    from utm.wire.datum import GeoidGridMissingError, load_geoid

    path = mf.write_tlog(tmp_path / "a.tlog", mf.flight(2, alt_ellipsoid=0))
    geoid = load_geoid_or_error()
    if isinstance(geoid, GeoidGridMissingError):
        if os.environ.get("UTM_REQUIRE_GEOID") == "1":  # .ci/run installs proj-data and sets it
            pytest.fail(f"UTM_REQUIRE_GEOID=1 but {geoid}")
        pytest.skip(str(geoid))
    summary, got = _bridge(path, geoid=geoid)
    assert summary.counters["alt_from_egm96"] == 2 and summary.dropped == {}
    # MSL 500.1 m + EGM96's N at 47.3977 N 8.5456 E (47.34 m)
    assert got[0][1].alt == pytest.approx(500.1 + geoid.height(47.3977, 8.5456), abs=1e-3)
    assert got[0][1].alt == pytest.approx(547.44, abs=0.01)
    with pytest.raises(GeoidGridMissingError) as missing:
        load_geoid(tmp_path / "none.gtx")
    summary, got = _bridge(path, geoid=missing.value)
    assert got == [] and summary.dropped == {"geoid_grid_missing": 2}


def test_time_backwards_no_gps_crc_and_unknown_do_not_lose_good_messages(tmp_path):
    enc = mf.encoder()
    t = mf.T0_US
    good = mf.flight(2)
    bad_crc = bytearray(mf.gpi(5000).pack(enc))
    bad_crc[-3] ^= 0xFF  # a payload byte: the checksum no longer matches
    frames = [
        (t, bytes(mf.gpi(900).pack(mf.encoder(9)))),  # system 9 never sent GPS_RAW_INT
        *good,
        (t + 300_000, bytes(mf.gpi(1000).pack(enc))),  # time_boot_ms went back
        (t + 300_000, bytes(bad_crc)),
        (t + 300_000, mf.unknown_frame()),
        (t + 300_000, bytes(mf.gps(t + 300_000).pack(enc))),
        (t + 300_000, bytes(mf.gpi(1300).pack(enc))),  # still decoded after all of that
    ]
    summary, got = _bridge(mf.write_tlog(tmp_path / "a.tlog", frames))
    assert summary.dropped == {"no_gps": 1, "time_backwards": 1, "crc": 1, "unknown_message": 1}
    assert [s.seq for _, s in got] == [0, 1, 2]
    assert got[-1][1].send_time_ns == mf.T0_US * 1000 + 300_000_000


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=4000))
def test_fuzz_random_bytes_never_crash_never_publish(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("fz") / "r.tlog"
    path.write_bytes(data)
    summary, got = _bridge(path)
    assert got == [] and summary.published == 0


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(1, 255)), min_size=1, max_size=8))
def test_fuzz_corrupted_tlog_publishes_only_states_of_the_clean_file(tmp_path_factory, flips):
    d = tmp_path_factory.mktemp("fz")
    clean = mf.write_tlog(d / "clean.tlog", mf.flight(10))
    _, expected = _bridge(clean)
    raw = bytearray(clean.read_bytes())
    for pos, xor in flips:
        raw[pos % len(raw)] ^= xor
    (d / "bad.tlog").write_bytes(bytes(raw))
    summary, got = _bridge(d / "bad.tlog")
    fields = {(s.lat, s.lon, s.alt, s.v_east, s.v_north, s.v_up, s.accuracy_h) for _, s in expected}
    times = {s.send_time_ns for _, s in expected}
    for _, s in got:
        assert (s.lat, s.lon, s.alt, s.v_east, s.v_north, s.v_up, s.accuracy_h) in fields
        # a hit SYSTEM_TIME (or tlog stamp, which no CRC protects) leaves the receive time, and says so
        assert s.send_time_ns in times or summary.counters.get("time_from_receiver", 0) > 0
    assert summary.published <= 10


@settings(max_examples=25, deadline=None)
@given(junk=st.lists(st.binary(min_size=1, max_size=600), min_size=1, max_size=5))
def test_fuzz_udp_bad_datagrams_never_swallow_the_next_good_ones(junk):
    from utm.bridge.mavlink import UdpSource

    source = UdpSource("127.0.0.1", 0)
    port = source._sock.getsockname()[1]
    enc = mf.encoder(sysid=3)
    bus = InMemoryBus()
    sub = bus.subscribe("utm/v2/**")
    pub = StatePublisher(bus, airspace="zurich", operator_id="op-1")
    stop = threading.Event()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for blob in junk:
            tx.sendto(blob, ("127.0.0.1", port))
        tx.sendto(bytes(mf.gps(mf.T0_US).pack(enc)), ("127.0.0.1", port))
        tx.sendto(bytes(mf.gpi(1000).pack(enc)), ("127.0.0.1", port))
    worker = threading.Thread(target=run_bridge, args=(source, pub, stop))
    worker.start()
    deadline = time.monotonic() + 5.0
    while pub.published < 1 and time.monotonic() < deadline:
        time.sleep(0.005)
    stop.set()
    worker.join(timeout=5)
    source.close()
    states = [decode_state(r.payload) for r in sub.drain()]
    assert [s.vehicle_id for s in states] == ["mav-3"]
    assert states[0].alt == pytest.approx(548.1)


def test_utm_global_position_is_ellipsoid_and_utc_and_supersedes_global_position_int(tmp_path):
    enc = mf.encoder(sysid=5)
    t = mf.T0_US
    frames = [
        (t, bytes(mf.gps(t).pack(enc))),
        (t, bytes(mf.gpi(1000).pack(enc))),  # published: no UTM_GLOBAL_POSITION seen yet
        (t, bytes(mf.utm_position(t + 50_000).pack(enc))),
        (t, bytes(mf.gpi(1100).pack(enc))),  # superseded from now on
        (t, bytes(mf.utm_position(t + 40_000).pack(enc))),  # UTC time went back
        (t, bytes(mf.utm_position(t + 60_000, flags=1 | 4 | 32 | 64).pack(enc))),  # no altitude
        (t, bytes(mf.utm_position(t + 70_000, flags=1 | 8 | 32 | 64).pack(enc))),  # no position
        (t, bytes(mf.utm_position(t + 80_000, flags=1 | 4 | 8).pack(enc))),  # no velocity
    ]
    summary, got = _bridge(mf.write_tlog(tmp_path / "u.tlog", frames))
    assert summary.dropped == {
        "superseded": 1,
        "time_backwards": 1,
        "altitude_datum": 1,
        "no_fix": 1,
        "no_velocity": 1,
    }
    assert len(got) == 2
    s = got[1][1]
    assert (s.seq, s.send_time_ns) == (1, (t + 50_000) * 1000)
    assert (s.lat, s.lon, s.alt) == pytest.approx((47.3978, 8.5457, 560.0))
    assert (s.v_north, s.v_east, s.v_up) == pytest.approx((-1.0, 4.0, -0.5))
    # 2.45 * 1.2 m = 2.94 -> HA3m; 1.96 * 2.5 m = 4.9 -> VA10m; 2.45 * 0.3 m/s = 0.735 -> SA1mps
    assert (s.accuracy_h, s.accuracy_v, s.speed_accuracy) == ("HA3m", "VA10m", "SA1mps")


def test_a_state_the_wire_refuses_is_counted_and_leaves_no_seq_gap(tmp_path):
    enc = mf.encoder()
    t = mf.T0_US
    frames = [
        (t, bytes(mf.gps(t).pack(enc))),
        (t, bytes(mf.gpi(1000).pack(enc))),
        (t, bytes(mf.gps(t, alt_ellipsoid=200_000_000).pack(enc))),  # 200 km: outside the wire's altitude bounds
        (t, bytes(mf.gpi(1100).pack(enc))),
        (t, bytes(mf.gps(t).pack(enc))),
        (t, bytes(mf.gpi(1200).pack(enc))),
    ]
    summary, got = _bridge(mf.write_tlog(tmp_path / "a.tlog", frames))
    assert summary.dropped == {"invalid_state": 1}
    assert [s.seq for _, s in got] == [0, 1]


def test_speed_paces_a_recording_by_its_time_stamps(tmp_path):
    path = mf.write_tlog(tmp_path / "a.tlog", mf.flight(6))  # 0.5 s of source time
    pub = StatePublisher(InMemoryBus(), airspace="zurich", operator_id="op-1")
    source = open_source(str(path))
    t0 = time.monotonic()
    run_bridge(source, pub, threading.Event(), speed=2.0)
    elapsed = time.monotonic() - t0
    source.close()
    assert pub.published == 6
    assert elapsed >= 0.25  # 0.5 s of stamps at 2x: it waited (no upper bound: the machine is shared)


def test_open_drone_id_location_track_speed_hour_and_enums(tmp_path):
    enc = mf.encoder(sysid=8)
    t = mf.T0_US  # 2026-09-21 ...: its seconds after the full hour
    after_hour_s = (t // 1_000_000) % 3600
    mac = bytes.fromhex("a1b2c3d4e5f6")
    frames = [
        (t, bytes(mf.odid_location(after_hour_s - 1.5, mac=mac).pack(enc))),  # another aircraft, track 90 deg
        (t, bytes(mf.odid_location(after_hour_s - 2.0, mac=mac).pack(enc))),  # its time went back
        (t, bytes(mf.odid_location(after_hour_s, alt_geo=-1000.0).pack(enc))),  # geodetic unknown
        (t, bytes(mf.odid_location(after_hour_s, direction=36100).pack(enc))),  # track unknown
        (t, bytes(mf.odid_location(after_hour_s - 1.0, direction=18000, h_acc=0).pack(enc))),  # own, south
        (t, bytes(mf.gps(t).pack(enc))),
        (t, bytes(mf.gpi(1000).pack(enc))),
        (t, bytes(mf.odid_location(after_hour_s).pack(enc))),  # own again, now superseded
    ]
    summary, got = _bridge(mf.write_tlog(tmp_path / "o.tlog", frames))
    assert summary.dropped == {"time_backwards": 1, "altitude_datum": 1, "no_velocity": 1, "superseded": 1}
    other, own = got[0][1], got[1][1]
    assert got[0][0] == "utm/v2/zurich/state/op-1/odid-a1b2c3d4e5f6"
    assert other.send_time_ns == t * 1000 - 1_500_000_000
    assert (other.lat, other.lon, other.alt) == pytest.approx((47.3979, 8.5458, 520.0))
    assert (other.v_east, other.v_north, other.v_up) == pytest.approx((5.0, 0.0, 1.0), abs=1e-9)
    assert (other.accuracy_h, other.accuracy_v, other.speed_accuracy) == ("HA10m", "VA10m", "SA1mps")
    assert own.vehicle_id == "mav-8" and own.accuracy_h is None
    assert (own.v_east, own.v_north) == pytest.approx((0.0, -5.0), abs=1e-9)
    assert [k for k, _ in got].count("utm/v2/zurich/state/op-1/mav-8") == 2  # own ODID, then GLOBAL_POSITION_INT


def test_open_drone_id_timestamp_across_the_hour_wrap_is_the_previous_hour():
    from utm.bridge.mavlink import MavlinkDecoder

    enc = mf.encoder(sysid=8)
    msg = mf.odid_location(3599.5, mac=b"\x01")
    msg.pack(enc)  # sets the source system
    hour_ns = 1_790_000_000 // 3600 * 3600 * 10**9
    state = MavlinkDecoder().decode(msg, hour_ns + 200_000_000)  # received 0.2 s into the next hour
    assert state.send_time_ns == hour_ns - 500_000_000


def test_a_missing_tlog_or_device_is_a_clear_error() -> None:
    from utm.bridge.mavlink_source import open_source

    for missing in ("/nonexistent/flight.tlog", "flight.tlog", "/dev/nonexistent-ttyUSB9"):
        with pytest.raises(FileNotFoundError, match=r"no such \.tlog file or device"):
            open_source(missing)
