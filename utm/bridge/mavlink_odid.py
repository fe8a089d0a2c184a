"""MAVLink ``OPEN_DRONE_ID_LOCATION`` (ASTM F3411 Location, as MAVLink common.xml carries it) -> a wire state.

``altitude_geodetic`` is WGS84 (unknown -1000 -> ``altitude_datum``; the
barometric altitude is never used); track (cdeg clockwise from true north)
and horizontal speed give ``v_east = s sin(track)``, ``v_north = s
cos(track)``; vertical speed is up-positive; the ``MAV_ODID_*_ACC`` enums are
F3411's categories in F3411's order, one to one (index 0 = unknown);
``timestamp`` (s after the full UTC hour) is placed in the receive time's
hour, or the one before across a wrap.
"""

from __future__ import annotations

import math
from typing import Any, Final

from utm.wire import VehicleState

__all__ = ["odid_location_state"]

# OPEN_DRONE_ID_LOCATION (MAVLink common.xml): "unknown" values, and the MAV_ODID_*_ACC enums, whose
# order is F3411's own (index 0 = unknown), so they map onto the wire's F3411 categories one to one.
_ODID_ALT_UNKNOWN: Final = -1000.0
_ODID_DIRECTION_UNKNOWN: Final = 36100
_ODID_SPEED_UNKNOWN: Final = 25500
_ODID_VSPEED_UNKNOWN: Final = 6300
_ODID_TIME_UNKNOWN: Final = 0xFFFF
_ODID_H: Final = (
    *("HAUnknown", "HA10NM", "HA4NM", "HA2NM", "HA1NM", "HA05NM", "HA03NM", "HA01NM", "HA005NM"),
    *("HA30m", "HA10m", "HA3m", "HA1m"),
)
_ODID_V: Final = ("VAUnknown", "VA150m", "VA45m", "VA25m", "VA10m", "VA3m", "VA1m")
_ODID_S: Final = ("SAUnknown", "SA10mps", "SA3mps", "SA1mps", "SA03mps")


def odid_location_state(msg: Any, receive_ns: int, vehicle_id: str) -> tuple[VehicleState, bool] | str:
    """``(state, source_timed)``, or the drop reason (``no_fix``, ``altitude_datum``, ``no_velocity``)."""
    if msg.latitude == 0 and msg.longitude == 0:
        return "no_fix"
    if msg.altitude_geodetic <= _ODID_ALT_UNKNOWN:
        return "altitude_datum"  # the barometric altitude is not a datum we can convert
    if (
        msg.direction >= _ODID_DIRECTION_UNKNOWN
        or msg.speed_horizontal >= _ODID_SPEED_UNKNOWN
        or msg.speed_vertical >= _ODID_VSPEED_UNKNOWN
    ):
        return "no_velocity"
    source_timed = msg.timestamp < _ODID_TIME_UNKNOWN and 0.0 <= msg.timestamp < 3600.0
    if not source_timed:
        send_ns = receive_ns
    else:
        hour_ns = receive_ns - receive_ns % 3_600_000_000_000
        send_ns = hour_ns + round(msg.timestamp * 1e9)
        if send_ns > receive_ns + 600_000_000_000:
            send_ns -= 3_600_000_000_000
    track = math.radians(msg.direction / 100.0)
    speed = msg.speed_horizontal / 100.0
    state = VehicleState(
        vehicle_id=vehicle_id,
        seq=0,  # assigned by the publisher
        send_time_ns=max(send_ns, 0),
        lat=msg.latitude * 1e-7,
        lon=msg.longitude * 1e-7,
        alt=float(msg.altitude_geodetic),
        v_east=speed * math.sin(track),  # track is clockwise from true north
        v_north=speed * math.cos(track),
        v_up=msg.speed_vertical / 100.0,  # up positive in OPEN_DRONE_ID_LOCATION
        accuracy_h=_ODID_H[msg.horizontal_accuracy] if 0 < msg.horizontal_accuracy < len(_ODID_H) else None,
        accuracy_v=_ODID_V[msg.vertical_accuracy] if 0 < msg.vertical_accuracy < len(_ODID_V) else None,
        speed_accuracy=_ODID_S[msg.speed_accuracy] if 0 < msg.speed_accuracy < len(_ODID_S) else None,
    )
    return state, source_timed
