"""ROS 2 over rmw_zenoh: a drone's ``NavSatFix`` (+ a ``TwistStamped``) -> wire states.

rmw_zenoh (ROS 2's Zenoh middleware) puts each message of topic ``/T`` of
type ``pkg/msg/M`` on the key ``<domain_id>/T/pkg::msg::dds_::M_/<type hash>``
as CDR bytes, with an attachment of the publisher's sequence number,
its send time (ns, the publisher's system clock) and its 16-byte gid, in
Zenoh's own serialization (``zenoh.ext``).  CDR decoding is
[rosbags](https://pypi.org/project/rosbags/)' (its ROS 2 Jazzy type store);
the attachment is read with ``zenoh.ext.z_deserialize``.  This module maps.

What a ROS 2 drone must publish (one bridge per vehicle):

- ``NavSatFix`` (e.g. MAVROS ``/mavros/global_position/global``):
  ``status.status`` >= 0 (else ``no_fix``), ``latitude``/``longitude``,
  ``altitude`` **above the WGS84 ellipsoid** as the message defines it (NaN
  -> ``altitude_datum``); ``position_covariance`` (m², ENU) read as the
  policy's one sigma: ``accuracy_h`` from ``sqrt(max(c_xx, c_yy))``,
  ``accuracy_v`` from ``sqrt(c_zz)``, none when the covariance type is
  ``UNKNOWN``; ``header.stamp`` the time of the fix, UTC (0 -> the
  attachment's send time, else the receive time, counted
  ``time_from_receiver``).
- ``TwistStamped`` (e.g. MAVROS ``/mavros/global_position/raw/gps_vel``):
  ``twist.linear`` in an ENU world frame (REP 103: x east, y north, z up),
  no older than :data:`VELOCITY_MAX_AGE_NS` when a fix arrives, else
  ``no_velocity``.  No speed accuracy (the message carries none).

Drops: ``cdr`` (bytes rosbags cannot decode as the type), ``no_fix``,
``altitude_datum``, ``no_velocity``, ``time_backwards``; the publisher's own.
The attachment's sequence numbers feed the link meter (loss, ``source_seq``).
"""

from __future__ import annotations

import functools
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

from utm.bridge.pacing import BatchWindow
from utm.bridge.publish import StatePublisher
from utm.wire import VehicleState
from utm.wire.uncertainty import h_category_from_sigma, v_category_from_sigma

__all__ = [
    "NAVSATFIX",
    "TWIST_STAMPED",
    "VELOCITY_MAX_AGE_NS",
    "Attachment",
    "Drop",
    "Ros2Decoder",
    "decode_attachment",
    "run_bridge",
    "zenoh_key",
]

logger = logging.getLogger(__name__)

NAVSATFIX: Final = "sensor_msgs/msg/NavSatFix"
TWIST_STAMPED: Final = "geometry_msgs/msg/TwistStamped"
VELOCITY_MAX_AGE_NS: Final = 500_000_000
"""Oldest velocity (receive time) a fix may take."""


def zenoh_key(domain_id: int, topic: str, msgtype: str) -> str:
    """rmw_zenoh's key expression of a topic, any type hash: ``0/mavros/x/sensor_msgs::msg::dds_::NavSatFix_/*``."""
    pkg, kind, name = msgtype.split("/")
    return f"{domain_id}/{topic.strip('/')}/{pkg}::{kind}::dds_::{name}_/*"


@dataclass(frozen=True)
class Attachment:
    """rmw_zenoh's per-message attachment: publisher sequence number, send time (ns), gid."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes


def decode_attachment(raw: bytes | None) -> Attachment | None:
    """The attachment, or ``None`` if absent or not rmw_zenoh's (the message itself still counts)."""
    if not raw:
        return None
    from zenoh import ZBytes
    from zenoh.ext import Int64, ZDeserializeError, z_deserialize

    try:
        seq, stamp, gid = z_deserialize(tuple[Int64, Int64, bytes], ZBytes(raw))
    except (ZDeserializeError, TypeError, ValueError):
        return None
    return Attachment(int(seq), int(stamp), bytes(gid))


@dataclass(frozen=True)
class Drop:
    """A message the bridge refused, and why (a publisher drop reason)."""

    reason: str


@functools.lru_cache(maxsize=1)
def _typestore() -> Any:
    """rosbags' ROS 2 Jazzy type store (building it costs ~0.1 s: once per process)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class Ros2Decoder:
    """One vehicle's fixes and velocities; pure (times come in as arguments)."""

    def __init__(self, vehicle_id: str) -> None:
        self.vehicle_id = vehicle_id
        self._store = _typestore()
        self._velocity: tuple[int, float, float, float] | None = None  # (receive ns, east, north, up)
        self._last_send_ns: int | None = None
        self.time_from_receiver = 0
        self.source_timed = False

    def _cdr(self, payload: bytes, msgtype: str) -> Any:
        try:
            return self._store.deserialize_cdr(payload, msgtype)
        except Exception as exc:  # rosbags raises assorted errors on bytes it cannot decode
            logger.debug("%s not decoded: %s", msgtype, exc)
            return None

    def velocity(self, payload: bytes, receive_ns: int) -> Drop | None:
        msg = self._cdr(payload, TWIST_STAMPED)
        if msg is None:
            return Drop("cdr")
        v = msg.twist.linear
        if not all(math.isfinite(x) for x in (v.x, v.y, v.z)):
            return Drop("no_velocity")
        self._velocity = (receive_ns, float(v.x), float(v.y), float(v.z))
        return None

    def fix(self, payload: bytes, attachment: Attachment | None, receive_ns: int) -> VehicleState | Drop:
        msg = self._cdr(payload, NAVSATFIX)
        if msg is None:
            return Drop("cdr")
        lat, lon, alt = float(msg.latitude), float(msg.longitude), float(msg.altitude)
        if (
            msg.status.status < 0
            or not (math.isfinite(lat) and math.isfinite(lon))
            or not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0)
            or (lat == 0.0 and lon == 0.0)
        ):
            return Drop("no_fix")
        if not math.isfinite(alt):
            return Drop("altitude_datum")
        vel = self._velocity
        if vel is None or receive_ns - vel[0] > VELOCITY_MAX_AGE_NS:
            return Drop("no_velocity")
        stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        self.source_timed = True
        if stamp_ns > 0:
            send_ns = stamp_ns
        elif attachment is not None and attachment.source_timestamp_ns > 0:
            send_ns = attachment.source_timestamp_ns
        else:
            send_ns = receive_ns
            self.source_timed = False
        if self._last_send_ns is not None and send_ns <= self._last_send_ns:
            return Drop("time_backwards")
        self._last_send_ns = send_ns
        if not self.source_timed:
            self.time_from_receiver += 1
        sigma_h = sigma_v = None
        if msg.position_covariance_type != msg.COVARIANCE_TYPE_UNKNOWN:
            cov = [float(c) for c in msg.position_covariance]
            if all(math.isfinite(c) and c >= 0.0 for c in (cov[0], cov[4], cov[8])):
                sigma_h, sigma_v = math.sqrt(max(cov[0], cov[4])), math.sqrt(cov[8])
        return VehicleState(
            vehicle_id=self.vehicle_id,
            seq=0,  # assigned by the publisher
            send_time_ns=send_ns,
            lat=lat,
            lon=lon,
            alt=alt,
            v_east=vel[1],
            v_north=vel[2],
            v_up=vel[3],
            accuracy_h=h_category_from_sigma(sigma_h) if sigma_h else None,
            accuracy_v=v_category_from_sigma(sigma_v) if sigma_v else None,
        )


def run_bridge(
    session: Any,
    publisher: StatePublisher,
    stop: threading.Event,
    *,
    vehicle_id: str,
    fix_topic: str,
    velocity_topic: str,
    domain_id: int = 0,
    on_ready: Callable[[], None] | None = None,
) -> None:
    """Subscribe on ``session`` (the ROS 2 Zenoh network) to the two topics and publish until ``stop``.

    Zenoh callbacks only hand samples on (a queue); this loop decodes and publishes.
    """
    decoder = Ros2Decoder(vehicle_id)
    window = BatchWindow(publisher)
    inbox: queue.Queue[tuple[str, bytes, bytes | None, int]] = queue.Queue(maxsize=100_000)

    def handler(kind: str) -> Callable[[Any], None]:
        def on_sample(sample: Any) -> None:
            att = sample.attachment
            item = (kind, sample.payload.to_bytes(), att.to_bytes() if att is not None else None, time.time_ns())
            try:
                inbox.put_nowait(item)
            except queue.Full:
                publisher_drops.append(kind)

        return on_sample

    publisher_drops: list[str] = []
    subs = [
        session.declare_subscriber(zenoh_key(domain_id, fix_topic, NAVSATFIX), handler("fix")),
        session.declare_subscriber(zenoh_key(domain_id, velocity_topic, TWIST_STAMPED), handler("vel")),
    ]
    if on_ready is not None:
        on_ready()
    try:
        while not stop.is_set():
            while publisher_drops:
                publisher_drops.pop()
                publisher.drop("queue_full")
            try:
                kind, payload, raw_att, receive_ns = inbox.get(timeout=0.2)
            except queue.Empty:
                window.flush()
                continue
            publisher.count("messages")
            att = decode_attachment(raw_att)
            meter = publisher.link_meter
            if meter is not None and att is not None and kind == "fix":
                meter.observe_packet(vehicle_id, att.sequence_number % 2**32, arrival_ns=receive_ns, modulus=2**32)
            if kind == "vel":
                out: VehicleState | Drop | None = decoder.velocity(payload, receive_ns)
            else:
                out = decoder.fix(payload, att, receive_ns)
            if isinstance(out, Drop):
                publisher.drop(out.reason)
            elif out is not None:
                window.before_publish(receive_ns)
                publisher.publish(out, assign_seq=True, received_ns=receive_ns if decoder.source_timed else None)
    finally:
        for sub in subs:
            sub.undeclare()
        window.flush()
        if decoder.time_from_receiver:
            publisher.count("time_from_receiver", decoder.time_from_receiver)
