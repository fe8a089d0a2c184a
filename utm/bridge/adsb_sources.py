"""Input formats of the ADS-B bridge besides AVR lines: Beast binary, SBS/BaseStation, readsb traces,
OpenSky state vectors.  Each turns its input into :class:`~utm.bridge.adsb.RawFrame` (raw Mode S,
decoded by pyModeS in :class:`~utm.bridge.adsb.AdsbBridge`) or :class:`~utm.bridge.adsb.StateVector`
(already decoded by the receiver or the network), or ``None`` for an input unit it could not read
(the bridge counts it ``malformed_line`` and goes on).

- **Beast binary** (dump1090/readsb port 30005, ``--write-beast`` files): ``0x1a`` escape framing
  with a 12 MHz MLAT counter, a signal byte and a 7- or 14-byte Mode S frame.  No maintained library
  exposes this framing publicly (pyModeS's parser is private to its CLI; ``traffic``'s needs pandas
  and is not a runtime dependency), so :class:`BeastFramer` frames it here; the Mode S bits inside
  are left to pyModeS.  Time stamps: the MLAT counter counts from the receiver's start, so a
  recording's times are ``start + (counter - first counter) / 12 MHz``; a live source is stamped
  with the receive time.
- **SBS / BaseStation** (port 30003): CSV already decoded by the receiver.  ``MSG,3`` positions carry
  *pressure* altitude only and SBS has no GNSS-minus-baro, so they are refused
  (``altitude_baro_only``), never published as geometric; ``MSG,4`` velocities are taken.
- **readsb ``trace_full`` JSON** (globe history): points ``[dt, lat, lon, alt_baro, gs, track, flags,
  baro_rate, details, source, alt_geom, geom_rate, ...]`` after ``timestamp``; ``alt_geom`` is
  WGS84 ellipsoid height per readsb's documentation.
- **OpenSky state vectors**: the REST ``/states/all`` answer (``{"time": .., "states": [[icao24,
  callsign, country, time_position, last_contact, lon, lat, baro_altitude, on_ground, velocity,
  true_track, vertical_rate, sensors, geo_altitude, squawk, spi, position_source, category]]}``, SI
  units) and ``traffic``'s records of them (JSON list, or pandas' column layout; ``timestamp``/
  ``last_position`` in ms, feet, knots, ft/min), as in its samples (``ambulances/rega_zh.json.gz``).
  ``geo_altitude`` is taken as the aircraft's GNSS height, HAE like ADS-B's.
"""

from __future__ import annotations

import datetime as dt
import gzip
import json
import math
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, Final

from utm.bridge.adsb import RawFrame, StateVector, parse_line

__all__ = [
    "FORMATS",
    "BeastFramer",
    "Event",
    "beast_file_events",
    "columns_to_rows",
    "line_events",
    "live_events",
    "opensky_rest_events",
    "read_recording",
    "readsb_trace_events",
    "sbs_event",
    "sniff_format",
    "split_lines",
    "tcp_chunks",
    "traffic_records_events",
]

Event = RawFrame | StateVector | None

FORMATS: Final = ("auto", "lines", "beast", "sbs", "readsb", "opensky")

_FT: Final = 0.3048
_KT: Final = 1852.0 / 3600.0
_FPM: Final = _FT / 60.0
_BEAST_ESC: Final = 0x1A
_BEAST_LEN: Final = {0x31: 2, 0x32: 7, 0x33: 14, 0x34: 2}  # payload bytes after the 6+1 header: AC, short, long
_BEAST_TICK_HZ: Final = 12e6


class BeastFramer:
    """Incremental Beast framing: :meth:`feed` bytes in any chunks, get ``(counter, signal, hex)`` out.

    Mode A/C (``'1'``) and status (``'4'``) messages are counted in :attr:`skipped`; bytes that are no
    frame (no ``0x1a`` type byte where one must be) are resynchronised over and counted in
    :attr:`garbage` bytes.  A frame is never yielded from bytes that did not all belong to it.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.skipped = 0
        self.garbage = 0

    def feed(self, chunk: bytes) -> Iterator[tuple[int, int, str]]:
        buf = self._buf
        buf += chunk
        i = 0
        n = len(buf)
        while True:
            j = buf.find(_BEAST_ESC, i)
            if j < 0:
                self.garbage += n - i
                i = n
                break
            self.garbage += j - i
            if j + 1 >= n:
                i = j
                break
            kind = buf[j + 1]
            size = _BEAST_LEN.get(kind)
            if size is None:  # 0x1a 0x1a outside a frame, or not Beast: skip the escape byte
                self.garbage += 1
                i = j + 1
                continue
            body = bytearray()
            k = j + 2
            need = 7 + size
            broken = False
            while len(body) < need and k < n:
                b = buf[k]
                if b == _BEAST_ESC:
                    if k + 1 >= n:
                        break
                    if buf[k + 1] != _BEAST_ESC:  # an unescaped 0x1a: the frame was cut, a new one starts
                        broken = True
                        break
                    k += 1
                body.append(b)
                k += 1
            if broken:
                self.garbage += k - j
                i = k
                continue
            if len(body) < need:  # wait for more bytes
                i = j
                break
            i = k
            if kind in (0x31, 0x34):
                self.skipped += 1
                continue
            counter = int.from_bytes(body[:6], "big")
            yield counter, body[6], body[7:].hex().upper()
        del buf[:i]
        if len(buf) > 1 << 16:  # a partial "frame" this long is garbage
            self.garbage += len(buf)
            buf.clear()


def beast_file_events(path: Path, *, start: float, chunk: int = 1 << 16) -> Iterator[Event]:
    """Raw frames of a Beast file, timed ``start + (counter - first counter) / 12 MHz``."""
    framer = BeastFramer()
    first: int | None = None
    with path.open("rb") as f:
        while data := f.read(chunk):
            for counter, _signal, hexstr in framer.feed(data):
                if first is None:
                    first = counter
                ticks = counter - first
                if ticks < 0:  # the counter went back: a receiver restart inside the file
                    yield RawFrame(hexstr, start - 1.0)  # counted time_backwards downstream, never reordered
                    continue
                yield RawFrame(hexstr, start + ticks / _BEAST_TICK_HZ)


def beast_socket_events(chunks: Iterable[bytes]) -> Iterator[Event]:
    """Raw frames of a live Beast stream (port 30005), without a time stamp: the bridge stamps the receive time
    (the MLAT counter is no clock time, so it is no source time stamp either)."""
    framer = BeastFramer()
    for data in chunks:
        for _counter, _signal, hexstr in framer.feed(data):
            yield RawFrame(hexstr, None)


def tcp_chunks(host: str, port: int, *, stop: Callable[[], bool], timeout_s: float = 0.5) -> Iterator[bytes]:
    """Bytes from a receiver's TCP port until ``stop()`` or the peer closes."""
    import socket

    with socket.create_connection((host, port), timeout=5.0) as sock:
        sock.settimeout(timeout_s)
        while not stop():
            try:
                chunk = sock.recv(65536)
            except TimeoutError:
                continue
            if not chunk:
                break
            yield chunk


def split_lines(chunks: Iterable[bytes]) -> Iterator[str]:
    """Text lines of a byte stream (AVR, SBS); a 64 KiB run without a newline is passed on as one bad line."""
    buf = b""
    for chunk in chunks:
        buf += chunk
        *lines, buf = buf.split(b"\n")
        if len(buf) > 1 << 16:
            lines.append(buf)
            buf = b""
        for raw in lines:
            yield raw.decode("ascii", errors="replace")
    if buf:
        yield buf.decode("ascii", errors="replace")


def live_events(fmt: str, chunks: Iterable[bytes]) -> Iterator[Event]:
    """Events of a live TCP feed in ``fmt``: ``avr`` (30002), ``beast`` (30005) or ``sbs`` (30003)."""
    if fmt == "beast":
        yield from beast_socket_events(chunks)
    elif fmt in ("avr", "sbs", "lines"):
        yield from line_events(split_lines(chunks))
    else:
        raise ValueError(f"unknown live format {fmt!r}; one of avr, beast, sbs")


# -- SBS ------------------------------------------------------------------------------------
def _num(x: str) -> float | None:
    if not x.strip():
        return None
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(x)
    return v


def sbs_event(line: str) -> Event:
    """One SBS/BaseStation line (``MSG,<type>,...``, 22 fields); ``None`` if malformed."""
    f = line.strip().split(",")
    if len(f) < 22 or f[0] != "MSG":
        return None
    try:
        when = dt.datetime.strptime(f"{f[6]} {f[7]}", "%Y/%m/%d %H:%M:%S.%f").replace(tzinfo=dt.UTC)
        alt_ft, gs_kt, track, lat, lon, vr_fpm = (_num(f[i]) for i in (11, 12, 13, 14, 15, 16))
    except ValueError:
        return None
    icao = f[4].strip()
    if len(icao) != 6:
        return None
    if lat is not None and not (-90 <= lat <= 90 and -180 <= lon <= 180 if lon is not None else False):
        return None
    return StateVector(
        icao=icao,
        t=when.timestamp(),
        lat=lat if lon is not None else None,
        lon=lon if lat is not None else None,
        alt_baro=None if alt_ft is None else alt_ft * _FT,  # SBS altitude is Mode C: pressure altitude
        ground_speed=None if gs_kt is None else gs_kt * _KT,
        track=track,
        vertical_rate=None if vr_fpm is None else vr_fpm * _FPM,
    )


def line_events(lines: Iterable[str]) -> Iterator[Event]:
    """AVR, time-stamped AVR, CSV, jet1090 JSON or SBS lines; blank lines are skipped."""
    for line in lines:
        s = line.strip()
        if not s:
            continue
        yield sbs_event(s) if s.startswith("MSG,") else parse_line(s)


# -- readsb / OpenSky -----------------------------------------------------------------------
def _f(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float):
        return None
    v = float(x)
    return v if math.isfinite(v) else None


def readsb_trace_events(doc: Any) -> Iterator[Event]:
    """Points of a readsb ``trace_full`` document."""
    if not isinstance(doc, dict) or not isinstance(doc.get("trace"), list):
        yield None
        return
    icao, t0 = doc.get("icao"), _f(doc.get("timestamp"))
    if not isinstance(icao, str) or t0 is None:
        yield None
        return
    icao = icao.lstrip("~")  # "~" marks a non-ICAO (TIS-B) address
    for p in doc["trace"]:
        if not isinstance(p, list) or len(p) < 12 or _f(p[0]) is None:
            yield None
            continue
        details = p[8] if isinstance(p[8], dict) else {}
        geom_rate, baro_rate = _f(p[11]), _f(p[7])
        rate = geom_rate if geom_rate is not None else baro_rate
        alt_geom = _f(p[10])
        yield StateVector(
            icao=icao,
            t=t0 + float(p[0]),
            lat=_f(p[1]),
            lon=_f(p[2]),
            alt_geo=None if alt_geom is None else alt_geom * _FT,
            alt_baro=None if _f(p[3]) is None else float(p[3]) * _FT,  # "ground" -> None
            ground_speed=None if _f(p[4]) is None else float(p[4]) * _KT,
            track=_f(p[5]),
            vertical_rate=None if rate is None else rate * _FPM,
            category=details.get("category") if isinstance(details.get("category"), str) else None,
        )


def opensky_rest_events(doc: Any) -> Iterator[Event]:
    """Rows of an OpenSky REST ``/states/all`` answer (SI units)."""
    states = doc.get("states") if isinstance(doc, dict) else None
    if not isinstance(states, list):
        yield None
        return
    for s in states:
        if not isinstance(s, list) or len(s) < 17 or not isinstance(s[0], str):
            yield None
            continue
        t = _f(s[3]) if _f(s[3]) is not None else _f(s[4])
        if t is None:
            yield None
            continue
        yield StateVector(
            icao=s[0],
            t=t,
            lat=_f(s[6]),
            lon=_f(s[5]),
            alt_geo=_f(s[13]),
            alt_baro=_f(s[7]),
            ground_speed=_f(s[9]),
            track=_f(s[10]),
            vertical_rate=_f(s[11]),
            category=s[17] if len(s) > 17 and isinstance(s[17], int) and not isinstance(s[17], bool) else None,
        )


def columns_to_rows(doc: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """pandas' ``to_json`` "columns" layout (``{column: {row: value}}``, as some of traffic's samples are
    stored) as records, in row order."""
    index: dict[str, None] = {}
    for col in doc.values():
        index.update(dict.fromkeys(col))
    order = sorted(index, key=lambda k: (0, int(k)) if k.isdigit() else (1, k))
    return [{name: col.get(k) for name, col in doc.items()} for k in order]


def traffic_records_events(rows: Any) -> Iterator[Event]:
    """``traffic``'s state-vector records (ms, ft, kt, ft/min), sorted by time as they are stored."""
    if not isinstance(rows, list):
        yield None
        return
    for r in rows:
        if not isinstance(r, dict) or not isinstance(r.get("icao24"), str):
            yield None
            continue
        t_ms = _f(r.get("last_position")) or _f(r.get("timestamp"))
        if t_ms is None:
            yield None
            continue

        def conv(key: str, factor: float, r: dict[str, Any] = r) -> float | None:
            v = _f(r.get(key))
            return None if v is None else v * factor

        yield StateVector(
            icao=r["icao24"],
            t=t_ms / 1000.0,
            lat=_f(r.get("latitude")),
            lon=_f(r.get("longitude")),
            alt_geo=conv("geoaltitude", _FT),
            alt_baro=conv("altitude", _FT),
            ground_speed=conv("groundspeed", _KT),
            track=_f(r.get("track")),
            vertical_rate=conv("vertical_rate", _FPM),
            category=r.get("category") if isinstance(r.get("category"), int | str) else None,
        )


# -- recordings -----------------------------------------------------------------------------
def _load_json(path: Path) -> Any:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", encoding="utf-8") as f:
        return json.load(f)


def sniff_format(path: Path) -> str:
    """``beast``, ``readsb``, ``opensky`` (a JSON document) or ``lines`` (AVR, CSV, jet1090 JSON, SBS)."""
    if path.suffix == ".gz":
        return "opensky" if ".json" in path.suffixes else "lines"
    with path.open("rb") as f:
        head = f.read(4096)
    if head[:1] == b"\x1a":
        return "beast"
    if head.lstrip()[:1] == b"[" or path.suffix == ".json":
        return "readsb" if b'"trace"' in head else "opensky"
    return "lines"


def read_recording(path: Path, fmt: str = "auto", *, start: float) -> Iterator[Event]:
    """The events of a recording in ``fmt`` (:data:`FORMATS`; ``auto`` sniffs); ``start`` times Beast files."""
    if fmt == "auto":
        fmt = sniff_format(path)
    if fmt == "beast":
        yield from beast_file_events(path, start=start)
    elif fmt in ("readsb", "opensky"):
        try:
            doc = _load_json(path)
        except (OSError, ValueError, EOFError):
            yield None
            return
        if isinstance(doc, dict) and "trace" in doc:
            yield from readsb_trace_events(doc)
        elif isinstance(doc, dict) and doc and all(isinstance(v, dict) for v in doc.values()):
            yield from traffic_records_events(columns_to_rows(doc))
        elif isinstance(doc, dict):
            yield from opensky_rest_events(doc)
        else:
            yield from traffic_records_events(doc)
    elif fmt in ("lines", "sbs"):
        with path.open("r", encoding="ascii", errors="replace") as f:
            yield from line_events(f)
    else:
        raise ValueError(f"unknown format {fmt!r}; one of {', '.join(FORMATS)}")
