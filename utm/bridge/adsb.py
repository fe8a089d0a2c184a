"""ADS-B bridge: raw Mode S (AVR text lines, timestamped hex) -> ``VehicleState`` via ``pyModeS`` 3.x.

Decoding is pyModeS's :class:`pyModeS.PipeDecoder` (CRC, even/odd CPR
pairs within ``pair_window`` = 10 s for a global position, then local
decoding from the last accepted position, its own motion-consistency
check).  This module only frames input lines and turns pyModeS's results
into wire states; it parses no Mode S bits itself.

Inputs (:func:`parse_line`; Beast binary, SBS, readsb traces and OpenSky state vectors are framed in
:mod:`utm.bridge.adsb_sources`):

- AVR, as dump1090/readsb serve on port 30002 and write with ``--raw``:
  ``*8D40621D58C382D690C8AC2863A7;`` (no time stamp: the receive time is used);
- a time stamp then AVR: ``1457996400.5 *8D...;``;
- CSV with the time then the hex first: ``1457996400,"8D406B90...",406B90,19`` (pyModeS's sample format);
- JSON lines with ``timestamp`` and ``frame``, as jet1090/rs1090 write them (and as the real flight in
  ``traffic``'s samples is stored): ``{"timestamp": 1720248189.5, "frame": "8f3933...", ...}``.

Policy (``docs/bridges.md``):

- **Vehicle id** ``icao-<address>`` in lower case (``icao-40621d``).
- **Time**: ``send_time_ns`` is the message's time stamp (receiver time;
  for AVR without one, the bridge's receive time).  A message older than
  the last one of the same aircraft is dropped (``time_backwards``).
- **Altitude**: the wire carries height above the WGS84 ellipsoid.
  TC 20-22 positions carry GNSS height (HAE in DO-260B) and are used as
  is.  TC 9-18 positions carry barometric (pressure) altitude; it is
  converted with the aircraft's own "GNSS minus baro" difference from a
  TC 19 message no older than ``max_geo_baro_age_s``; without one the state
  is refused (``altitude_baro_only``), never published as if geometric.
- **Velocity**: TC 19 subtypes 1/2 (ground speed, track, vertical rate) no
  older than ``max_velocity_age_s``; airspeed/heading (subtypes 3/4) are not
  ground velocity and do not count (``no_velocity`` until a ground one comes); nor
  does one without a vertical rate.
- **Accuracy**: ``accuracy_h`` from the latest NACp (TC 29/31) with F3411's
  categories, which follow NACp's table (NACp 0 -> ``HAUnknown``);
  ``accuracy_v`` from GVA (TC 31 v2); ``speed_accuracy`` from NACv (TC 19).
  NIC is a containment (integrity) radius, not an accuracy, and is not mapped.
- **Drops** (counted on the :class:`~utm.bridge.publish.StatePublisher`):
  ``malformed_line``, ``undecodable`` (pyModeS refused the hex),
  ``crc``, ``no_position`` (position message without a resolved
  position yet: unmatched/pending CPR, bootstrap), ``no_velocity``,
  ``altitude_baro_only``, ``time_backwards``, ``implausible_jump``
  (implied speed above ``max_speed_mps`` beyond a ``jump_margin_m``).
"""

from __future__ import annotations

import logging
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

import msgspec
import pyModeS
import pyModeS.util

from utm.bridge.publish import StatePublisher
from utm.wire import VehicleState
from utm.wire.messages import HorizontalAccuracy, SpeedAccuracy, VerticalAccuracy
from utm.wire.uncertainty import h_category_from_nacp, speed_category_from_nacv, v_category_from_gva

__all__ = [
    "AdsbBridge",
    "RawFrame",
    "StateVector",
    "parse_line",
    "vehicle_id_for",
]

logger = logging.getLogger(__name__)

_FT: Final = 0.3048
_KT: Final = 1852.0 / 3600.0
_FPM: Final = _FT / 60.0
_EARTH_R: Final = 6_371_008.8

_HEX = re.compile(r"^[0-9A-Fa-f]{14}$|^[0-9A-Fa-f]{28}$")
_AVR = re.compile(r"^\*([0-9A-Fa-f]+);$")


@dataclass(frozen=True, slots=True)
class RawFrame:
    """One Mode S message as hex, with the receiver time stamp (s since the Unix epoch) if the source has one."""

    hex: str
    t: float | None


def parse_line(line: str) -> RawFrame | None:
    """Frame one input line (AVR, ``time AVR``, or ``time,"hex",...``); ``None`` if it is none of them."""
    s = line.strip()
    if not s:
        return None
    t: float | None = None
    if s[0] == "{":
        return _parse_json_line(s)
    if "," in s:
        parts = s.split(",")
        try:
            t = float(parts[0])
        except ValueError:
            return None
        s = parts[1].strip().strip('"')
    elif " " in s:
        head, _, s = s.partition(" ")
        try:
            t = float(head)
        except ValueError:
            return None
        s = s.strip()
    m = _AVR.match(s)
    if m is not None:
        s = m.group(1)
    if _HEX.match(s) is None or (t is not None and not (math.isfinite(t) and t >= 0)):
        return None
    return RawFrame(s.upper(), t)


def _parse_json_line(s: str) -> RawFrame | None:
    try:
        doc = msgspec.json.decode(s)
    except msgspec.DecodeError:
        return None
    if not isinstance(doc, dict):
        return None
    t, frame = doc.get("timestamp"), doc.get("frame")
    if not isinstance(frame, str) or _HEX.match(frame) is None:
        return None
    if t is not None and (isinstance(t, bool) or not isinstance(t, int | float) or not (math.isfinite(t) and t >= 0)):
        return None
    return RawFrame(frame.upper(), None if t is None else float(t))


def vehicle_id_for(icao: str) -> str:
    """``icao-<address>`` in lower case: the wire id of an aircraft's 24-bit address."""
    return f"icao-{icao.lower()}"


@dataclass(frozen=True, slots=True)
class StateVector:
    """A decoded aircraft state (OpenSky state vector, readsb trace point, SBS message), SI units.

    ``t``: s since the Unix epoch (of the position, where the source says); ``alt_geo``: geometric
    height (m, taken as WGS84 ellipsoid height, as ADS-B's GNSS height is); ``alt_baro``: pressure
    altitude (m), used only with the same aircraft's ``geo_minus_baro`` (m); ``track``: degrees
    clockwise from true north; ``vertical_rate`` up-positive (m/s); ``category``: emitter category
    (``"A7"``) or OpenSky's number, if the source has it.  A field the source lacks is ``None``.
    """

    icao: str
    t: float
    lat: float | None = None
    lon: float | None = None
    alt_geo: float | None = None
    alt_baro: float | None = None
    ground_speed: float | None = None
    track: float | None = None
    vertical_rate: float | None = None
    geo_minus_baro: float | None = None
    category: str | int | None = None


@dataclass
class _Track:
    emitter_category: str | int | None = None
    last_t: float | None = None
    velocity: tuple[float, float, float, float] | None = None  # t, v_east, v_north, v_up
    geo_minus_baro: tuple[float, float] | None = None  # t, metres
    last_fix: tuple[float, float, float] | None = None  # t, lat, lon
    accuracy_h: HorizontalAccuracy | None = None
    accuracy_v: VerticalAccuracy | None = None
    speed_accuracy: SpeedAccuracy | None = None


def _distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * _EARTH_R * math.asin(min(1.0, math.sqrt(a)))


class AdsbBridge:
    """Feed raw frames in (:meth:`feed`); publishes a ``VehicleState`` per usable position message."""

    def __init__(
        self,
        publisher: StatePublisher,
        *,
        max_velocity_age_s: float = 10.0,
        max_geo_baro_age_s: float = 30.0,
        max_speed_mps: float = 400.0,
        jump_margin_m: float = 1000.0,
        clock: Callable[[], float] = time.time,
        retime: bool = False,
        on_published: Callable[[VehicleState, str | int | None], None] | None = None,
        live: bool = False,
    ) -> None:
        self.publisher = publisher
        self.max_velocity_age_s = max_velocity_age_s
        self.max_geo_baro_age_s = max_geo_baro_age_s
        self.max_speed_mps = max_speed_mps
        self.jump_margin_m = jump_margin_m
        self.clock = clock
        self.decoder = pyModeS.PipeDecoder(pair_window=10.0)
        self._tracks: dict[str, _Track] = {}
        self.retime = retime
        self.time_offset_s = 0.0
        """Added to every published ``send_time_ns``: with ``retime``, now minus the first message's time stamp."""
        self.on_published = on_published
        """Called with each state published and the aircraft's emitter category, if known (registration)."""
        self._offset_set = False
        self.live = live
        """A live source: a message with its own time stamp then gives the link meter a delay (receive - stamp)."""
        self._received_ns: int | None = None

    def note_time(self, t: float) -> None:
        """With ``retime``, the first time stamp seen sets :attr:`time_offset_s` (a recording replayed as live)."""
        if self.retime and not self._offset_set:
            self.time_offset_s = self.clock() - t
            self._offset_set = True

    def feed_line(self, line: str) -> VehicleState | None:
        """Frame and feed one input line; a line that is no frame is dropped as ``malformed_line``."""
        self.publisher.count("lines")
        frame = parse_line(line)
        if frame is None:
            if line.strip():
                self.publisher.drop("malformed_line")
            return None
        return self.feed(frame)

    def feed(self, frame: RawFrame) -> VehicleState | None:
        """Decode one frame; publish and return the state it completes, if any.  Never raises on bad input."""
        pub = self.publisher
        pub.count("messages")
        t = frame.t if frame.t is not None else self.clock()
        self._received_ns = time.time_ns() if self.live and frame.t is not None else None
        self.note_time(t)
        # pyModeS's DF reader first: three frames in four of a receiver's feed are Comm-B/ACAS/altitude
        # replies, which carry no ADS-B state; decoding them fully only to drop them costs most of the time
        if pyModeS.util.df(frame.hex) not in (17, 18):
            pub.count("not_adsb")
            return None
        try:
            r = self.decoder.decode(frame.hex, timestamp=t)
        except Exception:  # a decoder bug on hostile bytes must not stop the bridge
            logger.debug("pyModeS raised on %s", frame.hex, exc_info=True)
            pub.drop("undecodable")
            return None
        if "error" in r:
            pub.drop("undecodable")
            return None
        df = r.get("df")
        if df not in (17, 18):  # DF 0/4/5/16/20/21: address/parity, no CRC to check here; not ADS-B
            pub.count("not_adsb")
            return None
        if r.get("crc_valid") is not True:
            pub.drop("crc")
            return None
        if r.get("icao") is None:
            pub.drop("undecodable")
            return None
        tc = r.get("typecode")
        tr = self._tracks.setdefault(str(r["icao"]), _Track())
        if tr.last_t is not None and t < tr.last_t:
            pub.drop("time_backwards")
            return None
        tr.last_t = t
        if tc == 19:
            self._take_velocity(tr, r, t)
            return None
        if tc in (29, 31):
            self._take_accuracy(tr, r)
            pub.count("status_messages")
            return None
        if tc is not None and (9 <= tc <= 18 or 20 <= tc <= 22):
            return self._position(tr, str(r["icao"]), int(tc), r, t)
        if tc is not None and 1 <= tc <= 4:  # identification: the emitter category (DO-260B: TC 4 = set A ...)
            cat = r.get("category")
            if isinstance(cat, int) and 0 <= cat <= 7:
                tr.emitter_category = f"{'DCBA'[tc - 1]}{cat}"
            pub.count("identification")
            return None
        pub.count("other_adsb")
        return None

    # -- per message type ---------------------------------------------------------------
    def _take_velocity(self, tr: _Track, r: dict[str, Any], t: float) -> None:
        if (speed_acc := speed_category_from_nacv(r.get("nac_v"))) is not None:
            tr.speed_accuracy = speed_acc
        diff = r.get("geo_minus_baro")
        if diff is not None:
            tr.geo_minus_baro = (t, float(diff) * _FT)
        gs, trk = r.get("groundspeed"), r.get("track")
        if gs is None or trk is None:
            self.publisher.count("velocity_airspeed_only")
            return
        vr = r.get("vertical_rate")
        if vr is None:  # not "level": unknown; a guessed v_up would be an unstated assumption
            self.publisher.count("velocity_no_vertical_rate")
            return
        v = float(gs) * _KT
        th = math.radians(float(trk))
        tr.velocity = (t, v * math.sin(th), v * math.cos(th), float(vr) * _FPM)

    def _take_accuracy(self, tr: _Track, r: dict[str, Any]) -> None:
        if (acc_h := h_category_from_nacp(r.get("nac_p"))) is not None:
            tr.accuracy_h = acc_h
        if (acc_v := v_category_from_gva(r.get("gva"))) is not None:
            tr.accuracy_v = acc_v

    def _position(self, tr: _Track, icao: str, tc: int, r: dict[str, Any], t: float) -> VehicleState | None:
        pub = self.publisher
        lat, lon, alt_raw = r.get("latitude"), r.get("longitude"), r.get("altitude")
        if lat is None or lon is None:
            pub.drop("no_position")
            return None
        if alt_raw is None:
            pub.drop("no_altitude")
            return None
        if tc >= 20:
            alt = float(alt_raw) * _FT  # GNSS height (HAE)
        elif tr.geo_minus_baro is not None and t - tr.geo_minus_baro[0] <= self.max_geo_baro_age_s:
            alt = float(alt_raw) * _FT + tr.geo_minus_baro[1]
        else:
            pub.drop("altitude_baro_only")
            return None
        return self._emit(tr, icao, t, float(lat), float(lon), alt)

    def _emit(self, tr: _Track, icao: str, t: float, lat: float, lon: float, alt: float) -> VehicleState | None:
        """Publish a position (HAE altitude) with the track's ground velocity, after the plausibility checks."""
        pub = self.publisher
        if tr.velocity is None or t - tr.velocity[0] > self.max_velocity_age_s:
            pub.drop("no_velocity")
            return None
        if tr.last_fix is not None:
            t0, lat0, lon0 = tr.last_fix
            reach = self.max_speed_mps * max(0.0, t - t0) + self.jump_margin_m
            if _distance_m(lat0, lon0, lat, lon) > reach:
                pub.drop("implausible_jump")
                return None
        tr.last_fix = (t, lat, lon)
        vid = vehicle_id_for(icao)
        _, ve, vn, vu = tr.velocity
        state = VehicleState(
            vehicle_id=vid,
            seq=0,
            send_time_ns=round((t + self.time_offset_s) * 1e9),
            lat=lat,
            lon=lon,
            alt=alt,
            v_east=ve,
            v_north=vn,
            v_up=vu,
            accuracy_h=tr.accuracy_h,
            accuracy_v=tr.accuracy_v,
            speed_accuracy=tr.speed_accuracy,
        )
        out = pub.publish(state, assign_seq=True, received_ns=self._received_ns)
        if out is not None and self.on_published is not None:
            self.on_published(out, tr.emitter_category)
        return out

    # -- decoded state vectors (OpenSky, readsb traces, SBS) --------------------------------
    def feed_vector(self, sv: StateVector) -> VehicleState | None:
        """One decoded state vector (no Mode S bits left to decode): the same checks, then publish."""
        pub = self.publisher
        pub.count("messages")
        self._received_ns = time.time_ns() if self.live else None
        self.note_time(sv.t)
        icao = sv.icao.upper()
        if re.fullmatch(r"[0-9A-F]{6}", icao) is None:
            pub.drop("undecodable")
            return None
        tr = self._tracks.setdefault(icao, _Track())
        if tr.last_t is not None and sv.t < tr.last_t:
            pub.drop("time_backwards")
            return None
        tr.last_t = sv.t
        if sv.category is not None:
            tr.emitter_category = sv.category
        if sv.ground_speed is not None and sv.track is not None and sv.vertical_rate is not None:
            th = math.radians(sv.track)
            tr.velocity = (sv.t, sv.ground_speed * math.sin(th), sv.ground_speed * math.cos(th), sv.vertical_rate)
        if sv.geo_minus_baro is not None:
            tr.geo_minus_baro = (sv.t, sv.geo_minus_baro)
        if sv.lat is None or sv.lon is None:  # e.g. SBS MSG,4 (velocity only), MSG,1 (callsign)
            pub.count("no_position_in_message")
            return None
        if sv.alt_geo is not None:
            alt = sv.alt_geo
        elif sv.alt_baro is None:
            pub.drop("no_altitude")
            return None
        elif tr.geo_minus_baro is not None and sv.t - tr.geo_minus_baro[0] <= self.max_geo_baro_age_s:
            alt = sv.alt_baro + tr.geo_minus_baro[1]
        else:
            pub.drop("altitude_baro_only")
            return None
        return self._emit(tr, icao, sv.t, sv.lat, sv.lon, alt)

    def feed_event(self, ev: RawFrame | StateVector | None) -> VehicleState | None:
        """A raw frame, a state vector, or ``None`` (an input the source's framer could not read)."""
        if ev is None:
            self.publisher.drop("malformed_line")
            return None
        if isinstance(ev, StateVector):
            return self.feed_vector(ev)
        return self.feed(ev)
