"""PX4 ULog bridge on two real logs from pyulog's test data (``tests/bridge/data/ulog/README.md``), in-memory bus.

Faults are injected into the loaded log (pyulog's own arrays), never into
a log utm wrote: the bytes stay PX4's.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from utm.bridge.msl import load_geoid_or_error
from utm.bridge.publish import StatePublisher
from utm.bridge.ulog import UlogFileError, decode_ulog, default_vehicle_id, load_ulog, run_bridge
from utm.transport.bus import InMemoryBus
from utm.wire import decode_batch, decode_state
from utm.wire.datum import Geoid, GeoidGridMissingError, load_geoid

DATA = Path(__file__).parent / "data" / "ulog"
SITL = DATA / "sample_px4_events.ulg"  # vehicle_global_position with alt_ellipsoid (PX4 SITL, Zurich)
CUBE = DATA / "sample_log_small.ulg"  # real Cube Orange: vehicle_gps_position only


@pytest.fixture(scope="module")
def sitl():
    return load_ulog(SITL)


@pytest.fixture(scope="module")
def cube():
    return load_ulog(CUBE)


def _topic(ulog, name):
    return next(d for d in ulog.data_list if d.name == name and d.multi_id == 0).data


def _publish(decoded, *, fleet=None, retime=False, speed=None):
    bus = InMemoryBus()
    sub = bus.subscribe("utm/v2/**", capacity=100_000)
    with StatePublisher(bus, airspace="zurich", operator_id="op-1", fleet=fleet) as pub:
        run_bridge(decoded, pub, threading.Event(), retime=retime, speed=speed)
    return pub.summary(), sub.drain()


def _states(samples):
    return [decode_state(s.payload) for s in samples]


def _fresh(path):
    """A log loaded anew, so a test may damage its arrays."""
    return load_ulog(path)


def test_global_position_stream_maps_ellipsoid_height_local_velocity_and_sigma(sitl):
    decoded = decode_ulog(sitl, default_vehicle_id(sitl, SITL))
    assert decoded.stream == "vehicle_global_position"
    summary, samples = _publish(decoded)
    gp, lp = _topic(sitl, "vehicle_global_position"), _topic(sitl, "vehicle_local_position")
    assert summary.published == len(gp["timestamp"]) == 109 and summary.dropped == {}
    states = _states(samples)
    assert {s.key for s in samples} == {"utm/v2/zurich/state/op-1/px4-sample_px4_events"}
    assert [s.seq for s in states] == list(range(109))
    # the estimate's time of validity; this SITL's boot clock is already UTC (its GPS offset is 0)
    assert [s.send_time_ns for s in states] == [int(t) * 1000 for t in gp["timestamp_sample"]]
    # altitude is the log's alt_ellipsoid, not its AMSL alt (they differ by up to 0.14 m in this log)
    i = int(np.argmax(np.abs(gp["alt"] - gp["alt_ellipsoid"])))
    assert states[i].alt == pytest.approx(float(gp["alt_ellipsoid"][i]))
    assert abs(states[i].alt - float(gp["alt"][i])) > 0.1
    # velocity: the local position with the same time of validity, NED -> ENU
    j = int(np.flatnonzero(lp["timestamp_sample"] == gp["timestamp_sample"][i])[0])
    assert (states[i].v_north, states[i].v_east, states[i].v_up) == pytest.approx(
        (float(lp["vx"][j]), float(lp["vy"][j]), -float(lp["vz"][j]))
    )
    # eph/epv are one sigma: 2.45 * 2.45 m = 6.0 m -> HA10m at the start, 2.45 * 0.12 m -> HA1m at the end
    assert (states[0].accuracy_h, states[0].accuracy_v) == ("HA10m", "VA10m")
    assert (states[-1].accuracy_h, states[-1].accuracy_v, states[-1].speed_accuracy) == ("HA1m", "VA1m", "SA03mps")
    assert all(s.lat == pytest.approx(47.39774, abs=1e-4) and s.lon == pytest.approx(8.54559, abs=1e-4) for s in states)


def test_gps_stream_of_a_real_flight_controller(cube):
    vehicle_id = default_vehicle_id(cube, CUBE)
    assert vehicle_id == "px4-000600000000383638393239510d0035002d"  # the Cube's own uuid
    decoded = decode_ulog(cube, vehicle_id)
    assert decoded.stream == "vehicle_gps_position"
    summary, samples = _publish(decoded)
    gps = _topic(cube, "vehicle_gps_position")
    assert summary.published == 32 and summary.dropped == {}
    assert summary.counters == {"messages": 32, "log_dropouts": 1}  # the logger's own dropout, counted
    s = _states(samples)[0]
    assert s.send_time_ns == int(gps["time_utc_usec"][0]) * 1000  # the GPS's own UTC, 2021-04-21
    assert (s.lat, s.lon) == pytest.approx((63.4170622, 10.4082151))
    assert s.alt == pytest.approx(106.766)  # alt_ellipsoid (mm); its MSL alt is 66.814 m
    assert (s.v_north, s.v_east, s.v_up) == pytest.approx((0.047, -0.059, -0.242), abs=1e-6)
    # eph 3.26 m -> 8.0 m -> HA10m; epv 6.98 m -> 13.7 m -> VA25m; s_variance_m_s 0.651 -> 1.6 m/s -> SA3mps
    assert (s.accuracy_h, s.accuracy_v, s.speed_accuracy) == ("HA10m", "VA25m", "SA3mps")


def test_each_refusal_is_counted_and_good_records_after_it_still_go_out():
    log = _fresh(SITL)
    gp, lp = _topic(log, "vehicle_global_position"), _topic(log, "vehicle_local_position")
    gp["lat"][3] = np.nan  # no_fix
    gp["lat"][4], gp["lon"][4] = 0.0, 0.0  # no_fix (0/0)
    gp["timestamp_sample"][6] = gp["timestamp_sample"][5]  # time_backwards (not after the previous)
    gp["alt_ellipsoid"][8] = np.nan  # the GPS's geoid separation (0 in SITL) fills it in: still published
    k = int(np.flatnonzero(lp["timestamp_sample"] == gp["timestamp_sample"][10])[0])
    lp["v_xy_valid"][k] = 0  # no_velocity
    decoded = decode_ulog(log, "drone-a")
    summary, samples = _publish(decoded)
    assert summary.dropped == {"no_fix": 2, "time_backwards": 1, "no_velocity": 1}
    states = _states(samples)
    assert len(states) == 105 and [s.seq for s in states] == list(range(105))  # no seq gap where refused
    assert states[5].send_time_ns == int(gp["timestamp_sample"][8]) * 1000  # records 3, 4 and 6 refused
    assert states[5].alt == pytest.approx(float(gp["alt"][8]))  # AMSL + this SITL GPS's separation, 0


def test_without_any_ellipsoid_height_a_position_is_refused_not_guessed():
    log = _fresh(SITL)
    gp = _topic(log, "vehicle_global_position")
    gp["alt_ellipsoid"][:] = np.nan
    _topic(log, "vehicle_gps_position")["altitude_ellipsoid_m"][:] = 0.0  # receiver gives no ellipsoid height
    summary, samples = _publish(decode_ulog(log, "drone-a"))
    assert samples == [] and summary.dropped == {"altitude_datum": 109}


@pytest.fixture(scope="module")
def egm96():
    geoid = load_geoid_or_error()
    if isinstance(geoid, GeoidGridMissingError):
        if os.environ.get("UTM_REQUIRE_GEOID") == "1":  # .ci/run installs proj-data and sets it
            pytest.fail(f"UTM_REQUIRE_GEOID=1 but {geoid}")
        pytest.skip(str(geoid))
    return geoid


def test_the_real_receivers_geoid_separation_is_egm96(cube, egm96: Geoid):
    gps = _topic(cube, "vehicle_gps_position")
    lat, lon = gps["lat"][0] * 1e-7, gps["lon"][0] * 1e-7
    separation = (int(gps["alt_ellipsoid"][0]) - int(gps["alt"][0])) * 1e-3  # 39.952 m, the Cube's u-blox
    assert separation == pytest.approx(egm96.height(lat, lon), abs=0.05)  # EGM96 at Trondheim: 39.958 m


def test_without_the_ellipsoid_height_msl_goes_through_egm96_and_matches_the_receiver(egm96: Geoid):
    log = _fresh(CUBE)
    gps = _topic(log, "vehicle_gps_position")
    truth = gps["alt_ellipsoid"].astype(float) * 1e-3
    gps["alt_ellipsoid"][:] = 0  # as a receiver that does not fill it in
    summary, samples = _publish(decode_ulog(log, "drone-a", egm96))
    assert summary.counters["alt_from_egm96"] == 32 and summary.dropped == {}
    assert [s.alt for s in _states(samples)] == pytest.approx(list(truth), abs=0.05)


def test_without_the_grid_msl_only_positions_are_refused_by_name(tmp_path):
    with pytest.raises(GeoidGridMissingError) as info:
        load_geoid(tmp_path / "none.gtx")
    log = _fresh(CUBE)
    _topic(log, "vehicle_gps_position")["alt_ellipsoid"][:] = 0
    summary, samples = _publish(decode_ulog(log, "drone-a", info.value))
    assert samples == [] and summary.dropped == {"geoid_grid_missing": 32}


def test_a_log_without_gps_utc_is_refused():
    log = _fresh(CUBE)
    _topic(log, "vehicle_gps_position")["time_utc_usec"][:] = 0
    summary, samples = _publish(decode_ulog(log, "drone-a"))
    assert samples == [] and summary.dropped == {"no_utc": 32}


def test_gps_fix_below_3d_and_invalid_velocity_are_refused():
    log = _fresh(CUBE)
    gps = _topic(log, "vehicle_gps_position")
    gps["fix_type"][:5] = 2
    gps["vel_ned_valid"][5] = 0
    summary, samples = _publish(decode_ulog(log, "drone-a"))
    assert summary.dropped == {"no_fix": 5, "no_velocity": 1} and len(samples) == 26


def test_a_gps_utc_that_goes_back_is_refused_though_the_log_clock_goes_on():
    log = _fresh(CUBE)
    gps = _topic(log, "vehicle_gps_position")
    gps["time_utc_usec"][10] = gps["time_utc_usec"][9]  # the send time would repeat
    summary, samples = _publish(decode_ulog(log, "drone-a"))
    assert summary.dropped == {"time_backwards": 1} and len(samples) == 31
    sends = [s.send_time_ns for s in _states(samples)]
    assert sends == sorted(set(sends))


def test_fleet_batches_span_one_tick_and_retime_starts_now(sitl):
    before = time.time_ns()
    summary, samples = _publish(decode_ulog(sitl, "drone-a"), fleet="fleet-1", retime=True)
    after = time.time_ns()
    assert {s.key for s in samples} == {"utm/v2/zurich/batch/op-1/fleet-1"}
    batches = [decode_batch(s.payload) for s in samples]
    states = [st for b in batches for st in b.states]
    assert len(states) == 109 and summary.puts == len(batches)
    assert 1 < len(batches) < 109
    for b in batches:  # a batch spans under 50 ms of the log's time, never the whole log
        assert b.states[-1].send_time_ns - b.states[0].send_time_ns < 50_000_000
    assert before <= states[0].send_time_ns <= after
    gp = _topic(sitl, "vehicle_global_position")
    span_ns = (int(gp["timestamp_sample"][-1]) - int(gp["timestamp_sample"][0])) * 1000
    assert states[-1].send_time_ns - states[0].send_time_ns == span_ns  # one constant shift


def test_files_pyulog_cannot_read_are_a_clear_error(tmp_path):
    bad = tmp_path / "not.ulg"
    bad.write_bytes(b"ULog\x01\x12\x35" + b"\x00" * 3)
    with pytest.raises(UlogFileError, match="not a readable ULog"):
        load_ulog(bad)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=3000))
def test_fuzz_random_bytes_are_refused_or_publish_nothing(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("fz") / "r.ulg"
    path.write_bytes(data)
    try:
        log = load_ulog(path)
    except UlogFileError:
        return
    summary, samples = _publish(decode_ulog(log, "drone-a"))
    assert samples == [] and summary.published == 0


_CUBE_BYTES = CUBE.read_bytes()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(flips=st.lists(st.tuples(st.integers(0, len(_CUBE_BYTES) - 1), st.integers(1, 255)), min_size=1, max_size=6))
def test_fuzz_byte_flips_in_a_real_log_never_crash_and_publish_only_wire_valid_states(tmp_path_factory, flips):
    raw = bytearray(_CUBE_BYTES)
    for pos, xor in flips:
        raw[pos] ^= xor
    path = tmp_path_factory.mktemp("fz") / "f.ulg"
    path.write_bytes(bytes(raw))
    try:
        log = load_ulog(path)
    except UlogFileError:
        return
    decoded = decode_ulog(log, "drone-a")
    summary, samples = _publish(decoded)
    # ULog has no checksum: a flipped value bit is undetectable, so the guarantee is the wire's bounds,
    # the checks above and the accounting: every record read is published or dropped, by reason
    assert summary.published + sum(summary.dropped.values()) == summary.counters.get("messages", 0)
    assert len(samples) == summary.published <= 32
    for s in samples:
        decode_state(s.payload)  # validates against the wire types again on the receiving side
