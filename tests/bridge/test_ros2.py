"""ROS 2 over rmw_zenoh: CDR made by rosbags' own serializer, attachments by zenoh.ext's, on real Zenoh sessions.

No ROS 2 is installed here, so a test session plays the drone: it puts
what rmw_zenoh puts (key ``<domain>/<topic>/<type>/<hash>``, CDR payload,
the (sequence number, send time, gid) attachment in Zenoh's serialization).
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from zenoh.ext import Int64, z_serialize

from tests.transport.loopback import free_port
from utm.bridge.linkstats import LinkMeter
from utm.bridge.publish import StatePublisher
from utm.bridge.ros2 import NAVSATFIX, TWIST_STAMPED, Ros2Decoder, decode_attachment, run_bridge, zenoh_key
from utm.transport.bus import InMemoryBus
from utm.wire import decode_state

T0_NS = 1_790_000_000_000_000_000
HASH = "RIHS01_" + "ab" * 32  # any type hash: the bridge subscribes to all of them


def _store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


STORE = _store()
T = STORE.types


def _header(t_ns: int):
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id="map"
    )


def fix_cdr(t_ns: int, *, status: int = 0, alt: float = 520.0, cov_type: int = 2, lat: float = 47.3977) -> bytes:
    cov = np.array([0.64, 0, 0, 0, 0.81, 0, 0, 0, 2.25], dtype=np.float64)  # sigma 0.8 / 0.9 / 1.5 m
    msg = T[NAVSATFIX](
        header=_header(t_ns),
        status=T["sensor_msgs/msg/NavSatStatus"](status=status, service=1),
        latitude=lat,
        longitude=8.5456,
        altitude=alt,
        position_covariance=cov,
        position_covariance_type=cov_type,
    )
    return bytes(STORE.serialize_cdr(msg, NAVSATFIX))


def twist_cdr(t_ns: int, east: float = 3.0, north: float = -4.0, up: float = 0.5) -> bytes:
    v3 = T["geometry_msgs/msg/Vector3"]
    msg = T[TWIST_STAMPED](
        header=_header(t_ns), twist=T["geometry_msgs/msg/Twist"](linear=v3(x=east, y=north, z=up), angular=v3(0, 0, 0))
    )
    return bytes(STORE.serialize_cdr(msg, TWIST_STAMPED))


def attachment(seq: int, t_ns: int) -> bytes:
    return z_serialize((Int64(seq), Int64(t_ns), bytes(range(16)))).to_bytes()


def test_attachment_is_rmw_zenohs_33_bytes():
    raw = attachment(5, T0_NS)
    assert len(raw) == 33  # int64 seq, int64 time, then the 16-byte gid with its length: PX4's RmwAttachment too
    att = decode_attachment(raw)
    assert att is not None and (att.sequence_number, att.source_timestamp_ns, att.gid) == (5, T0_NS, bytes(range(16)))
    assert decode_attachment(b"\x01\x02") is None and decode_attachment(None) is None


def test_fix_and_velocity_map_to_a_state_and_refusals_are_named():
    d = Ros2Decoder("drone-r")
    assert d.fix(fix_cdr(T0_NS), None, T0_NS).reason == "no_velocity"  # no velocity yet
    assert d.velocity(twist_cdr(T0_NS), T0_NS) is None
    s = d.fix(fix_cdr(T0_NS + 10**8), None, T0_NS + 10**8)
    assert isinstance(s, type(s)) and s.send_time_ns == T0_NS + 10**8  # header.stamp
    assert (s.lat, s.lon, s.alt) == pytest.approx((47.3977, 8.5456, 520.0))
    assert (s.v_east, s.v_north, s.v_up) == (3.0, -4.0, 0.5)  # REP 103 ENU
    # covariance read as one sigma: 2.448 * 0.9 m = 2.2 m -> HA3m; 1.96 * 1.5 m = 2.94 m -> VA3m
    assert (s.accuracy_h, s.accuracy_v, s.speed_accuracy) == ("HA3m", "VA3m", None)
    assert d.fix(fix_cdr(T0_NS + 10**8), None, T0_NS + 2 * 10**8).reason == "time_backwards"
    assert d.fix(fix_cdr(T0_NS + 3 * 10**8, status=-1), None, T0_NS).reason == "no_fix"
    assert d.fix(fix_cdr(T0_NS + 3 * 10**8, alt=float("nan")), None, T0_NS).reason == "altitude_datum"
    unknown = d.fix(fix_cdr(T0_NS + 4 * 10**8, cov_type=0), None, T0_NS + 4 * 10**8)
    assert unknown.accuracy_h is None and unknown.accuracy_v is None
    assert d.fix(fix_cdr(T0_NS + 5 * 10**8), None, T0_NS + 10**9).reason == "no_velocity"  # 0.9 s old
    assert d.fix(b"\x00\x01\x00\x00garbage", None, T0_NS).reason == "cdr"
    assert d.velocity(b"\x00", T0_NS).reason == "cdr"


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.binary(max_size=400))
def test_fuzz_random_payloads_never_crash_and_never_publish(data):
    d = Ros2Decoder("drone-r")
    d.velocity(twist_cdr(T0_NS), T0_NS)
    out = d.fix(data, decode_attachment(data), T0_NS)
    if not hasattr(out, "reason"):  # rosbags decoded the bytes: a fix it is, and a sane one
        assert -90 <= out.lat <= 90 and np.isfinite(out.alt)


def test_over_real_zenoh_states_go_out_with_loss_and_delay_measured():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    drone_conf = zenoh.Config()
    drone_conf.insert_json5("mode", '"peer"')
    drone_conf.insert_json5("scouting/multicast/enabled", "false")
    drone_conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    bridge_conf = zenoh.Config()
    bridge_conf.insert_json5("mode", '"peer"')
    bridge_conf.insert_json5("scouting/multicast/enabled", "false")
    bridge_conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    bus = InMemoryBus()
    out = bus.subscribe("utm/v2/**", capacity=1000)
    meter = LinkMeter()
    ready = threading.Event()
    stop = threading.Event()
    fix_key = "0/mavros/global_position/global/sensor_msgs::msg::dds_::NavSatFix_/" + HASH
    vel_key = "0/mavros/global_position/raw/gps_vel/geometry_msgs::msg::dds_::TwistStamped_/" + HASH
    assert zenoh_key(0, "/mavros/global_position/global", NAVSATFIX)[:-1] == fix_key[: -len(HASH)]
    with zenoh.open(drone_conf) as drone, zenoh.open(bridge_conf) as ros:
        pub = StatePublisher(bus, airspace="zurich", operator_id="op-1", link_meter=meter)
        args = (ros, pub, stop)
        kw = dict(vehicle_id="drone-r", fix_topic="/mavros/global_position/global",
                  velocity_topic="/mavros/global_position/raw/gps_vel", on_ready=ready.set)  # fmt: skip
        worker = threading.Thread(target=run_bridge, args=args, kwargs=kw)
        worker.start()
        try:
            assert ready.wait(10)
            fix_pub, vel_pub = drone.declare_publisher(fix_key), drone.declare_publisher(vel_key)
            deadline = time.monotonic() + 10
            while not (fix_pub.matching_status.matching and vel_pub.matching_status.matching):
                assert time.monotonic() < deadline, "the bridge's subscribers never matched"
                time.sleep(0.01)
            now = time.time_ns()
            vel_pub.put(twist_cdr(now), attachment=attachment(100, now))  # a velocity before the first fix
            deadline = time.monotonic() + 10
            while pub.summary().counters.get("messages", 0) < 1 and time.monotonic() < deadline:
                time.sleep(0.005)
            seq = 0
            for i in range(12):
                now = time.time_ns()
                vel_pub.put(twist_cdr(now), attachment=attachment(i, now))
                if i in (4, 5):  # two fixes lost on the way: the publisher numbered them
                    seq += 1
                    continue
                fix_pub.put(fix_cdr(now, lat=47.3977 + i * 1e-5), attachment=attachment(seq, now))
                seq += 1
                time.sleep(0.02)
            deadline = time.monotonic() + 10
            while pub.summary().counters.get("messages", 0) < 23 and time.monotonic() < deadline:
                time.sleep(0.01)  # 13 velocities and 10 fixes handled
        finally:
            stop.set()
            worker.join(timeout=10)
            pub.close()
    states = [decode_state(s.payload) for s in out.drain()]
    summary = pub.summary()
    # every fix accounted for; a fix that overtook its velocity on a loaded machine may find the last one stale
    assert len(states) + summary.dropped.get("no_velocity", 0) == 10 and set(summary.dropped) <= {"no_velocity"}
    assert len(states) >= 1 and [s.seq for s in states] == list(range(len(states)))
    assert {s.vehicle_id for s in states} == {"drone-r"}
    report = meter.report("drone-r")
    assert report is not None and report.loss_basis == "source_seq"
    assert report.loss_rate == pytest.approx(2 / 12)
    assert report.delay_basis == "source_time" and report.delay_max_s is not None and report.delay_max_s >= 0


@pytest.mark.integration
def test_utm_bridge_ros2_process_between_a_ros_network_and_a_schema_checking_subscriber():
    """``utm bridge ros2`` in its own process: this session is the drone's ROS 2 network and the utm subscriber."""
    import sys
    from pathlib import Path

    from tests.bridge.processes import interrupt, listening_peer, running, schema_validator

    validator = schema_validator("vehicle_state.schema.json")
    ros_ep, utm_ep = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    fix_key = "7/uav1/fix/sensor_msgs::msg::dds_::NavSatFix_/" + HASH
    vel_key = "7/uav1/vel/geometry_msgs::msg::dds_::TwistStamped_/" + HASH
    utm = str(Path(sys.executable).parent / "utm")
    cmd = [utm, "bridge", "ros2", "--operator", "op-r", "--vehicle", "uav1", "--fix-topic", "/uav1/fix"]
    cmd += ["--velocity-topic", "/uav1/vel", "--domain-id", "7", "--ros-connect", ros_ep, "--connect", utm_ep]
    cmd += ["--airspace", "ros-e2e", "--dev", "--for", "60"]
    got: list[dict] = []
    with zenoh.open(listening_peer(ros_ep, utm_ep)) as session:
        sub = session.declare_subscriber("utm/v2/ros-e2e/**", zenoh.handlers.FifoChannel(1000))
        fix_pub, vel_pub = session.declare_publisher(fix_key), session.declare_publisher(vel_key)
        with running(cmd) as proc:
            deadline = time.monotonic() + 40
            seq = 0
            while time.monotonic() < deadline and len(got) < 5:
                now = time.time_ns()
                vel_pub.put(twist_cdr(now), attachment=attachment(seq, now))
                fix_pub.put(fix_cdr(now), attachment=attachment(seq, now))
                fix_pub.put(b"\x00\x01\x00\x00 not CDR", attachment=attachment(seq + 1, now))  # between good ones
                seq += 2
                time.sleep(0.05)
                while (sample := sub.try_recv()) is not None:
                    doc = json.loads(sample.payload.to_bytes())
                    validator.validate(doc)
                    assert str(sample.key_expr) == "utm/v2/ros-e2e/state/op-r/uav1"
                    got.append(doc)
            text = interrupt(proc)
        sub.undeclare()
    assert proc.returncode == 0, text
    assert len(got) >= 5, text
    assert [d["seq"] for d in got] == list(range(len(got)))
    assert "cdr=" in text, text  # the bad payloads, counted and never published
