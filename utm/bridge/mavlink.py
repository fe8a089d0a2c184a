"""MAVLink bridge: ``GLOBAL_POSITION_INT`` + ``GPS_RAW_INT`` of each system -> wire ``VehicleState``.

Decoding is pymavlink's (``mavutil``, dialect ``ardupilotmega``, a superset
of ``common``, MAVLink 1 and 2 frames); this module only maps fields and
refuses what it cannot map honestly.  Sources (:mod:`utm.bridge.mavlink_source`):
``.tlog`` files (pymavlink's ``mavlogfile``; time stamps are the ground
station's receive times), ``udpin:HOST:PORT``, ``tcp:HOST:PORT`` and any
other ``mavutil`` connection string (a serial device).

Mapping (per system id; the vehicle id is ``mav-<sysid>`` unless mapped):

- position: ``GLOBAL_POSITION_INT.lat``/``lon`` (degE7).
- altitude: the wire wants height above the WGS84 ellipsoid, but
  ``GLOBAL_POSITION_INT.alt`` is MSL (mm).  The geoid separation
  ``N = GPS_RAW_INT.alt_ellipsoid - GPS_RAW_INT.alt`` is taken from the
  latest ``GPS_RAW_INT`` of the same system (the GPS receiver's own geoid
  model, at the same place), and ``alt = GLOBAL_POSITION_INT.alt + N``.
  Without ``alt_ellipsoid`` (MAVLink 1, or a receiver that leaves the
  extension at 0) the MSL altitude goes onto the ellipsoid with EGM96
  (:mod:`utm.bridge.msl`, counted ``alt_from_egm96``), else it is refused
  (``altitude_datum``, or ``geoid_grid_missing``).  ``relative_alt`` is above
  home, not a datum, and never used.
- velocity: ``vx``/``vy``/``vz`` are NED cm/s -> ``v_east = vy``,
  ``v_north = vx``, ``v_up = -vz`` in m/s.
- uncertainty: ``GPS_RAW_INT.h_acc``/``v_acc`` (mm) and ``vel_acc``
  (mm/s), 0 = unknown.  MAVLink does not say what confidence they are; the
  project policy (:mod:`utm.wire.uncertainty`, ``utm/containment-95``) reads
  them as one sigma, scales them to 95 % and takes the tightest F3411
  category that covers that.
- send time: ``time_boot_ms`` mapped to UTC with the system's latest
  ``SYSTEM_TIME`` (``time_unix_usec`` != 0); without one, the receive time
  (counted ``time_from_receiver``: delay is then not measurable).

``UTM_GLOBAL_POSITION`` (PX4's traffic message) carries the ellipsoid
altitude, UTC time and the accuracies itself; a system that sends it is
taken from it alone, and its ``GLOBAL_POSITION_INT`` are dropped as
``superseded`` (one estimate stream per vehicle).  Its ``flags`` must say
position, altitude and both velocities are available (else ``no_fix``,
``altitude_datum``, ``no_velocity``); without ``TIME_VALID`` the receive
time is used.

``OPEN_DRONE_ID_LOCATION`` (F3411 Location): ``altitude_geodetic`` is
WGS84 (unknown -1000 -> ``altitude_datum``; the barometric altitude is
never used); track (cdeg clockwise from true north) and horizontal speed
give ``v_east = s sin(track)``, ``v_north = s cos(track)``, vertical speed
is up-positive; its accuracy enums are F3411's, one to one; ``timestamp``
(s after the full UTC hour) is placed in the receive time's hour.  With a
non-zero ``id_or_mac`` it is another aircraft (vehicle ``odid-<hex>``);
with none it is the system's own broadcast, ``superseded`` once the system
has sent ``GLOBAL_POSITION_INT``/``UTM_GLOBAL_POSITION``.

Drop reasons (counted on the publisher): ``crc`` (bad checksum),
``bad_data`` (other framing errors), ``unknown_message`` (id not in the
dialect), ``no_gps`` (no ``GPS_RAW_INT`` of that system in the last
:data:`GPS_MAX_AGE_S`), ``no_fix`` (``fix_type`` < 3D or lat/lon 0/0),
``altitude_datum``/``geoid_grid_missing`` (no ellipsoid height), ``time_backwards``
(``time_boot_ms`` not increasing for that system), ``truncated`` (a
datagram ends inside a frame).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

from utm.bridge.mavlink_odid import odid_location_state
from utm.bridge.mavlink_source import (
    IDLE,
    TRUNCATED,
    MavutilSource,
    Source,
    TcpSource,
    TlogSource,
    UdpSource,
    open_source,
)
from utm.bridge.msl import GeoidChoice, ellipsoid_from_msl
from utm.bridge.pacing import BatchWindow, Pacer, Retimer
from utm.bridge.publish import StatePublisher
from utm.wire import VehicleState
from utm.wire.uncertainty import h_category_from_sigma, speed_category_from_sigma, v_category_from_sigma

__all__ = [
    "GPS_MAX_AGE_S",
    "Drop",
    "MavlinkDecoder",
    "MavutilSource",
    "TcpSource",
    "TlogSource",
    "UdpSource",
    "open_source",
    "run_bridge",
]

logger = logging.getLogger(__name__)

_AUTOPILOT: Final = 1
"""MAV_COMP_ID_AUTOPILOT1: the component whose frame sequence numbers measure a vehicle's link loss."""
GPS_MAX_AGE_S: Final = 2.0
"""Oldest ``GPS_RAW_INT`` (receive time) whose datum and accuracy a position may borrow."""

# UTM_DATA_AVAIL_FLAGS (MAVLink common.xml)
_UTM_TIME_VALID: Final = 1
_UTM_POSITION: Final = 4
_UTM_ALTITUDE: Final = 8
_UTM_VELOCITY: Final = 32 | 64  # horizontal and vertical


@dataclass(frozen=True)
class Drop:
    """A message the bridge refused, and why (a publisher drop reason)."""

    reason: str


@dataclass
class _Gps:
    receive_ns: int
    fix_type: int
    alt_mm: int
    alt_ellipsoid_mm: int
    h_acc_mm: int
    v_acc_mm: int
    vel_acc_mmps: int


@dataclass
class _System:
    gps: _Gps | None = None
    utc_minus_boot_ns: int | None = None
    last_boot_ms: int | None = None
    has_utm: bool = False
    has_position_stream: bool = False
    last_utm_time_us: int | None = None


class MavlinkDecoder:
    """Per-system state of a MAVLink stream; :meth:`decode` maps one pymavlink message.

    ``vehicle_ids`` maps a system id to a vehicle id (default ``mav-<sysid>``);
    ``geoid`` converts MSL altitudes of receivers without ``alt_ellipsoid``
    (:mod:`utm.bridge.msl`).
    States come out with ``seq=0``: the publisher assigns the wire ``seq``
    (``publish(state, assign_seq=True)``) once a state is valid, so a refused
    state leaves no gap that a receiver would count as link loss.
    """

    def __init__(self, vehicle_ids: dict[int, str] | None = None, geoid: GeoidChoice = None) -> None:
        self._vehicle_ids = dict(vehicle_ids or {})
        self._geoid = geoid
        self.alt_from_egm96 = 0
        self._systems: dict[int, _System] = {}
        self._odid_last_ns: dict[str, int] = {}
        self.time_from_receiver = 0
        self.source_timed = False
        """Whether the last state :meth:`decode` returned has a source time stamp (else the receive time)."""

    def vehicle_id(self, sysid: int) -> str:
        return self._vehicle_ids.get(sysid) or f"mav-{sysid}"

    def _timed(self, source_timed: bool) -> None:
        """Record whether the state about to be returned carries a source time stamp (:attr:`source_timed`)."""
        self.source_timed = source_timed
        if not source_timed:
            self.time_from_receiver += 1

    def decode(self, msg: Any, receive_ns: int) -> VehicleState | Drop | None:
        """A state, a :class:`Drop`, or ``None`` for a message that only updates the system's state or is unused."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return Drop("crc" if "crc" in str(getattr(msg, "reason", "")).lower() else "bad_data")
        if kind.startswith("UNKNOWN_"):
            return Drop("unknown_message")
        if kind == "GPS_RAW_INT":
            self._system(msg).gps = _Gps(
                receive_ns,
                msg.fix_type,
                msg.alt,
                getattr(msg, "alt_ellipsoid", 0),
                getattr(msg, "h_acc", 0),
                getattr(msg, "v_acc", 0),
                getattr(msg, "vel_acc", 0),
            )
            return None
        if kind == "SYSTEM_TIME":
            if msg.time_unix_usec:
                self._system(msg).utc_minus_boot_ns = msg.time_unix_usec * 1000 - msg.time_boot_ms * 1_000_000
            return None
        if kind == "GLOBAL_POSITION_INT":
            if self._system(msg).has_utm:
                return Drop("superseded")
            return self._position(msg, receive_ns)
        if kind == "UTM_GLOBAL_POSITION":
            return self._utm_position(msg, receive_ns)
        if kind == "OPEN_DRONE_ID_LOCATION":
            return self._odid_location(msg, receive_ns)
        return None

    def _system(self, msg: Any) -> _System:
        sysid = msg.get_srcSystem()
        system = self._systems.get(sysid)
        if system is None:
            system = self._systems[sysid] = _System()
        return system

    def _position(self, msg: Any, receive_ns: int) -> VehicleState | Drop:
        system = self._system(msg)
        system.has_position_stream = True
        if system.last_boot_ms is not None and msg.time_boot_ms <= system.last_boot_ms:
            return Drop("time_backwards")
        system.last_boot_ms = msg.time_boot_ms
        gps = system.gps
        if gps is None or abs(receive_ns - gps.receive_ns) > GPS_MAX_AGE_S * 1e9:
            return Drop("no_gps")
        if gps.fix_type < 3 or (msg.lat == 0 and msg.lon == 0):
            return Drop("no_fix")
        if gps.alt_ellipsoid_mm != 0:
            alt_mm = msg.alt + gps.alt_ellipsoid_mm - gps.alt_mm  # the receiver's own geoid separation
        else:
            alt = ellipsoid_from_msl(self._geoid, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
            if isinstance(alt, str):
                return Drop(alt)
            alt_mm = round(alt * 1000)
            self.alt_from_egm96 += 1
        if system.utc_minus_boot_ns is not None:
            send_ns = msg.time_boot_ms * 1_000_000 + system.utc_minus_boot_ns
        else:
            send_ns = receive_ns
        self._timed(system.utc_minus_boot_ns is not None)
        return self._state(
            msg.get_srcSystem(),
            send_ns,
            msg,
            alt_mm=alt_mm,
            h_acc_mm=gps.h_acc_mm,
            v_acc_mm=gps.v_acc_mm,
            vel_acc_mmps=gps.vel_acc_mmps,
        )

    def _utm_position(self, msg: Any, receive_ns: int) -> VehicleState | Drop:
        system = self._system(msg)
        system.has_utm = system.has_position_stream = True
        flags = msg.flags
        if not flags & _UTM_POSITION:
            return Drop("no_fix")
        if not flags & _UTM_ALTITUDE:
            return Drop("altitude_datum")
        if flags & _UTM_VELOCITY != _UTM_VELOCITY:
            return Drop("no_velocity")
        if flags & _UTM_TIME_VALID:
            if system.last_utm_time_us is not None and msg.time <= system.last_utm_time_us:
                return Drop("time_backwards")
            system.last_utm_time_us = msg.time
            send_ns = msg.time * 1000
        else:
            send_ns = receive_ns
        self._timed(bool(flags & _UTM_TIME_VALID))
        return self._state(
            msg.get_srcSystem(),
            send_ns,
            msg,
            alt_mm=msg.alt,  # WGS84 ellipsoid already (MAVLink common.xml, UTM_GLOBAL_POSITION.alt)
            h_acc_mm=msg.h_acc,
            v_acc_mm=msg.v_acc,
            vel_acc_mmps=msg.vel_acc,
        )

    def _odid_location(self, msg: Any, receive_ns: int) -> VehicleState | Drop:
        """F3411 Location (:mod:`utm.bridge.mavlink_odid`): whose it is, and its time order per aircraft."""
        id_bytes = bytes(msg.id_or_mac).rstrip(b"\0")
        system = self._system(msg)
        if id_bytes:
            vehicle_id = "odid-" + id_bytes.hex()  # another aircraft, heard by this system's RID receiver
        elif system.has_position_stream:
            return Drop("superseded")  # the system's own RID broadcast repeats what it already sent
        else:
            vehicle_id = self.vehicle_id(msg.get_srcSystem())
        out = odid_location_state(msg, receive_ns, vehicle_id)
        if isinstance(out, str):
            return Drop(out)
        state, source_timed = out
        last = self._odid_last_ns.get(vehicle_id)
        if last is not None and state.send_time_ns <= last:
            return Drop("time_backwards")
        self._odid_last_ns[vehicle_id] = state.send_time_ns
        self._timed(source_timed)
        return state

    def _state(
        self, sysid: int, send_ns: int, msg: Any, *, alt_mm: int, h_acc_mm: int, v_acc_mm: int, vel_acc_mmps: int
    ) -> VehicleState:
        """The wire state from degE7 lat/lon, NED cm/s velocity (``msg``) and an ellipsoid altitude in mm."""
        vehicle_id = self.vehicle_id(sysid)
        return VehicleState(
            vehicle_id=vehicle_id,
            seq=0,  # assigned by the publisher
            send_time_ns=max(send_ns, 0),
            lat=msg.lat * 1e-7,
            lon=msg.lon * 1e-7,
            alt=alt_mm * 1e-3,
            v_east=msg.vy * 1e-2,
            v_north=msg.vx * 1e-2,
            v_up=-msg.vz * 1e-2,
            # MAVLink's 0 is "unknown", not a perfect fix: None before the policy sees it
            accuracy_h=h_category_from_sigma(h_acc_mm * 1e-3) if h_acc_mm > 0 else None,
            accuracy_v=v_category_from_sigma(v_acc_mm * 1e-3) if v_acc_mm > 0 else None,
            speed_accuracy=speed_category_from_sigma(vel_acc_mmps * 1e-3) if vel_acc_mmps > 0 else None,
        )


def run_bridge(
    source: Source,
    publisher: StatePublisher,
    stop: threading.Event,
    *,
    vehicle_ids: dict[int, str] | None = None,
    geoid: GeoidChoice = None,
    speed: float | None = None,
    retime: bool = False,
    on_progress: Callable[[float], None] | None = None,
) -> None:
    """Read ``source`` into ``publisher`` until its end or ``stop``.

    ``speed`` paces a recording (source s per wall s; ``None`` = as fast as
    possible); ``retime`` shifts a recording's send times so its first state
    is sent now.  With a fleet publisher a batch spans one source tick
    (:class:`~utm.bridge.pacing.BatchWindow`) and is put when a live source
    goes idle.  Every message is counted (``messages``); refusals are
    publisher drops by reason (module docstring).  A publisher's link meter
    gets each state with the receive time where the send time is the
    vehicle's own stamp (delay), and the frame sequence numbers of each
    system's autopilot (component 1: loss; MAVLink numbers frames per
    system and component, so other components are a different count).
    """
    decoder = MavlinkDecoder(vehicle_ids, geoid)
    live = source.live
    pacer = Pacer(None if live else speed, stop)
    window = BatchWindow(publisher)
    shift = Retimer(retime and not live)
    for msg, receive_ns in source.messages(stop):
        if msg is IDLE:
            window.flush()
            continue
        publisher.count("messages")
        if msg is None:
            publisher.drop("bad_data")
            continue
        if msg is TRUNCATED:
            publisher.drop("truncated")
            continue
        if not pacer.wait(receive_ns):
            break
        try:
            out = decoder.decode(msg, receive_ns)
        except (AttributeError, TypeError, ValueError, OverflowError) as exc:
            logger.debug("message %s not mapped: %s", msg, exc)
            publisher.drop("bad_data")
            continue
        meter = publisher.link_meter
        if meter is not None and msg.get_srcComponent() == _AUTOPILOT and msg.get_type() != "BAD_DATA":
            meter.observe_packet(decoder.vehicle_id(msg.get_srcSystem()), msg.get_seq(), arrival_ns=receive_ns)
        if isinstance(out, Drop):
            publisher.drop(out.reason)
        elif out is not None:
            window.before_publish(receive_ns)
            state = shift(out)
            # the receive time only where the send time is the vehicle's own stamp: then the meter has a delay
            received = receive_ns + (shift.shift_ns or 0) if decoder.source_timed else None
            publisher.publish(state, assign_seq=True, received_ns=received)
        if on_progress is not None and not live:
            on_progress(source.percent)
    window.flush()
    if decoder.time_from_receiver:
        publisher.count("time_from_receiver", decoder.time_from_receiver)
    if decoder.alt_from_egm96:
        publisher.count("alt_from_egm96", decoder.alt_from_egm96)
    if isinstance(source, TcpSource) and source.disconnects:
        publisher.count("disconnects", source.disconnects)
