"""F3411 Remote ID bridge: ``RIDAircraftState`` -> wire ``VehicleState`` (the pure decoder).

The models are ``uas_standards``' (InterUSS's models of ASTM F3411-22a and
of the InterUSS test-data injection API).  They are decoded by their msgspec
twins (:mod:`utm.bridge.rid_models`: built from the library's own type hints
and defaults, strict on JSON types, ~100 times faster than
``ImplicitDict.parse``): a state that does not satisfy the model (wrong
type, unknown enum value, a missing required field) or whose timestamp is
not RFC 3339 with a time zone is refused as ``schema``.  This module maps
fields and refuses what it cannot map honestly;
:mod:`utm.bridge.rid_source` reads recordings and live USSs.

Two flavours of the same ``RIDAircraftState``:

- ``f3411``: F3411-22a (``uas_standards.astm.f3411.v22a.api``), what a
  USS's ``GET /uss/flights`` returns: ``timestamp`` is a ``Time`` object
  ``{"value": "...Z", "format": "RFC3339"}``;
- ``injection``: the InterUSS injection API and the uss_qualifier flight
  records (``uas_standards.interuss.automated_testing.rid.v1.injection``):
  ``timestamp`` is an RFC 3339 string, every field optional.

Mapping (F3411 Table 1):

- position: ``position.lat``/``lng`` (WGS84).
- altitude: ``position.alt`` is geodetic, height above the WGS84 ellipsoid:
  the wire's ``alt``, as is.  Its "unknown" ``-1000`` (or no ``alt``) is
  refused as ``altitude_datum``: ``pressure_altitude`` (standard atmosphere,
  1013.25 hPa) and ``height`` (above take-off or ground) are not a datum the
  wire can carry, and are never used.
- velocity: ``track`` is the ground track in degrees clockwise from true
  north, ``speed`` the ground speed (m/s), so ``v_east = speed sin(track)``,
  ``v_north = speed cos(track)``; ``vertical_speed`` is up-positive (m/s,
  WGS84-HAE), ``v_up`` as is.  F3411 sends track "unknown" (361) when the
  aircraft does not move horizontally, so 361 with a speed below F3411's
  speed resolution (0.25 m/s) is a hover (``v_east = v_north = 0``);
  otherwise an unknown track, speed (255) or vertical speed (63) is
  ``no_velocity``: zero would be a guess.  The saturated values (254.25 m/s,
  +-62 m/s: "this much or more") are ``velocity_saturated``, and values
  outside F3411's ranges ``out_of_range``.
- accuracy: ``position.accuracy_h``/``accuracy_v`` and ``speed_accuracy`` are
  F3411's categories, which the wire carries by name (95 % containment
  figures; :mod:`utm.wire.accuracy` and the uncertainty policy say what
  they become).  Absent in the source -> absent on the wire.
- send time: ``timestamp``, the time at which the state was valid (UTC):
  delay is measured from the source's own time stamp.
- ``extrapolated`` positions (computed, not measured) are refused as
  ``extrapolated``: the monitor judges estimates, not predictions.

Per flight, a state not newer than the last one decoded is refused:
``time_backwards`` if older; if equal it is the same state seen again (a
polled USS returns the current state until a newer one comes) and is
counted ``repeated``, not dropped.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any, Final, Literal

import msgspec
from implicitdict import ImplicitDict
from uas_standards.astm.f3411.v22a import api as f3411
from uas_standards.astm.f3411.v22a import constants as f3411c
from uas_standards.interuss.automated_testing.rid.v1 import injection

from utm.bridge.rid_models import F3411State, InjectionState
from utm.wire import VehicleState

__all__ = [
    "FLAVOURS",
    "MODELS",
    "VEHICLE_PREFIX",
    "Flavour",
    "RidDecoder",
    "RidDrop",
    "decode_state",
    "vehicle_id_of",
]

Flavour = Literal["f3411", "injection"]
FLAVOURS: Final[dict[Flavour, type[ImplicitDict]]] = {
    "f3411": f3411.RIDAircraftState,
    "injection": injection.RIDAircraftState,
}
"""The uas_standards model of each flavour."""
MODELS: Final[dict[Flavour, type[msgspec.Struct]]] = {"f3411": F3411State, "injection": InjectionState}
"""Their msgspec twins (:mod:`utm.bridge.rid_models`), which decode."""
_EPOCH: Final = dt.datetime(1970, 1, 1, tzinfo=dt.UTC)

VEHICLE_PREFIX: Final = "rid-"
"""Vehicle ids are ``rid-<F3411 flight id>`` (the publisher refuses an id that is not a key chunk)."""

_UNKNOWN_ALT: Final = -1000.0
_HOVER_SPEED: Final = f3411c.MinSpeedResolution


@dataclass(frozen=True)
class RidDrop:
    """A refused state and why (a publisher drop reason)."""

    reason: str
    detail: str = ""


def vehicle_id_of(flight_id: str) -> str:
    """The wire vehicle id of an F3411 flight id."""
    return VEHICLE_PREFIX + flight_id


def _enum_value(x: object) -> str | None:
    if x is None:
        return None
    return str(x.value) if isinstance(x, Enum) else str(x)


def _velocity(state: Any) -> tuple[float, float, float] | RidDrop:
    track, speed, vs = state.track, state.speed, state.vertical_speed
    if speed is None or speed == f3411c.SpecialSpeed:
        return RidDrop("no_velocity", "speed unknown")
    if vs is None or vs == f3411c.SpecialVerticalSpeed:
        return RidDrop("no_velocity", "vertical speed unknown")
    if not (math.isfinite(speed) and 0.0 <= speed <= f3411c.MaxSpeed):
        return RidDrop("out_of_range", f"speed {speed}")
    if not (math.isfinite(vs) and abs(vs) <= f3411c.MaxAbsVerticalSpeed):
        return RidDrop("out_of_range", f"vertical_speed {vs}")
    if speed == f3411c.MaxSpeed or abs(vs) == f3411c.MaxAbsVerticalSpeed:
        return RidDrop("velocity_saturated", f"speed {speed}, vertical_speed {vs}")
    if track is None or track == f3411c.SpecialTrackDirection:
        if speed < _HOVER_SPEED:
            return 0.0, 0.0, float(vs)
        return RidDrop("no_velocity", f"track unknown at speed {speed}")
    if not (math.isfinite(track) and f3411c.MinTrackDirection <= track < f3411c.MaxTrackDirection):
        # F3411-22a: [0, 360); v19 allowed (-360, 360), which the v22a model does not
        return RidDrop("out_of_range", f"track {track}")
    rad = math.radians(track)
    return speed * math.sin(rad), speed * math.cos(rad), float(vs)


def _timestamp_ns(text: str) -> int:
    """RFC 3339 with a zone -> ns since the epoch; ``ValueError`` otherwise.

    F3411: "The time zone must be 'Z'".  A time without a zone is refused rather than read as UTC: a
    source sending local time unmarked would be hours off.
    """
    when = dt.datetime.fromisoformat(text)
    if when.tzinfo is None:
        raise ValueError(f"timestamp {text!r} has no time zone")
    delta = when - _EPOCH
    return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1_000


def decode_state(raw: object, flavour: Flavour, vehicle_id: str) -> VehicleState | RidDrop:
    """One ``RIDAircraftState`` (parsed JSON) -> a ``VehicleState`` with ``seq`` 0, or why not.

    Never raises on bad input.  The publisher assigns ``seq`` and checks the
    wire's bounds (``invalid_state``).
    """
    if not isinstance(raw, Mapping):
        return RidDrop("malformed", f"state is a {type(raw).__name__}, not an object")
    try:
        state: Any = msgspec.convert(raw, MODELS[flavour], strict=True)
    except msgspec.ValidationError as exc:
        return RidDrop("schema", str(exc)[:200])
    ts = state.timestamp.value if flavour == "f3411" else state.timestamp
    if ts is None:
        return RidDrop("no_timestamp")
    try:
        t_ns = _timestamp_ns(ts)
    except (ValueError, OverflowError) as exc:
        return RidDrop("schema", str(exc)[:200])
    pos = state.position
    if pos is None or pos.lat is None or pos.lng is None:
        return RidDrop("no_position")
    if pos.extrapolated:
        return RidDrop("extrapolated")
    if pos.alt is None or pos.alt == _UNKNOWN_ALT:
        return RidDrop("altitude_datum", "no geodetic (WGS84) altitude; pressure altitude and height are not used")
    vel = _velocity(state)
    if isinstance(vel, RidDrop):
        return vel
    return VehicleState(
        vehicle_id=vehicle_id,
        seq=0,
        send_time_ns=t_ns,
        lat=float(pos.lat),
        lon=float(pos.lng),
        alt=float(pos.alt),
        v_east=vel[0],
        v_north=vel[1],
        v_up=vel[2],
        accuracy_h=_enum_value(pos.accuracy_h),  # type: ignore[arg-type]  # same names as the wire's
        accuracy_v=_enum_value(pos.accuracy_v),  # type: ignore[arg-type]
        speed_accuracy=_enum_value(state.speed_accuracy),  # type: ignore[arg-type]
    )


class RidDecoder:
    """Per-flight ordering on top of :func:`decode_state` (no I/O, no clock).

    ``shift_ns`` is added to every time stamp (``--retime`` of a recording).
    """

    def __init__(self, *, shift_ns: int = 0) -> None:
        self.shift_ns = shift_ns
        self._last_ns: dict[str, int] = {}

    def decode(self, flight_id: object, raw: object, flavour: Flavour) -> VehicleState | RidDrop | None:
        """A state to publish, a drop, or ``None`` for a state already decoded (``repeated``)."""
        if not isinstance(flight_id, str) or not flight_id:
            return RidDrop("no_flight_id")
        vid = vehicle_id_of(flight_id)
        out = decode_state(raw, flavour, vid)
        if isinstance(out, RidDrop):
            return out
        t_ns = out.send_time_ns + self.shift_ns
        last = self._last_ns.get(vid)
        if last is not None and t_ns <= last:
            return None if t_ns == last else RidDrop("time_backwards")
        self._last_ns[vid] = t_ns
        if self.shift_ns:
            out = msgspec.structs.replace(out, send_time_ns=t_ns)
        return out

    def forget(self, flight_id: str) -> None:
        """Drop the ordering state of a flight (it ended)."""
        self._last_ns.pop(vehicle_id_of(flight_id), None)
