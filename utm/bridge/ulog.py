"""PX4 ULog bridge: a ``.ulg`` file's position estimates -> wire ``VehicleState`` (decoding is pyulog's).

:func:`load_ulog` reads the file with pyulog (only the topics below);
:func:`decode_ulog` is the pure mapping (a loaded log in, time-ordered
states and drops out); :func:`run_bridge` replays them into a
:class:`~utm.bridge.publish.StatePublisher`.  A log is one vehicle.

Which stream (whatever the log really has, one per vehicle):

- ``vehicle_global_position`` (instance 0, the estimator PX4 flies on):
  ``lat``/``lon`` (deg), ``alt_ellipsoid`` (m above WGS84) when the log has
  it; otherwise ``alt`` (AMSL) plus the GPS receiver's own geoid separation
  (``vehicle_gps_position.alt_ellipsoid - alt``, no older than
  :data:`GPS_MAX_AGE_US`), else plus EGM96's (:mod:`utm.bridge.msl`, counted
  ``alt_from_egm96``), else refused (``altitude_datum``/``geoid_grid_missing``).  ``eph``/``epv``
  are the estimator's one-sigma errors.  Velocity: the same record's
  ``vel_n``/``vel_e``/``vel_d`` (old PX4), else the latest
  ``vehicle_local_position`` (``vx``/``vy``/``vz`` NED, ``evh`` its one-sigma
  horizontal velocity error) no older than :data:`VELOCITY_MAX_AGE_US`
  with ``v_xy_valid`` and ``v_z_valid``, else ``no_velocity``.
- otherwise ``vehicle_gps_position`` (logs without the global position):
  ``fix_type`` >= 3D, lat/lon/``alt_ellipsoid`` (both field layouts: the
  old ``lat`` degE7 / ``alt_ellipsoid`` mm and the new ``latitude_deg`` /
  ``altitude_ellipsoid_m``; without it the MSL ``alt`` with EGM96), ``vel_n_m_s``/``vel_e_m_s``/``vel_d_m_s`` if
  ``vel_ned_valid``, ``eph``/``epv``, ``s_variance_m_s`` (PX4: "GPS speed
  accuracy estimate", one sigma despite its name).

Accuracy: ``eph``/``epv``/``evh``/``s_variance_m_s`` are one sigma; the project
policy (:mod:`utm.wire.uncertainty`, ``utm/containment-95``) scales them to
95 % and takes the tightest F3411 category that covers that.

Time: ULog stamps are the vehicle's boot clock (µs).  UTC is the GPS's:
``time_utc_usec - timestamp`` of every ``vehicle_gps_position`` with a UTC
time, their median (the offset is early by the GPS driver's latency,
tens of ms).  A GPS record is sent at its own ``time_utc_usec``.  A log
without any GPS UTC is refused (``no_utc``): a boot clock is not UTC.  An
estimate is stamped at its ``timestamp_sample`` (the time it is valid for)
where the log has one.

Drops (publisher reasons): ``no_fix`` (lat/lon not finite, out of range or
0/0; GPS fix below 3D), ``altitude_datum``, ``geoid_grid_missing``, ``no_velocity``, ``no_utc``,
``time_backwards`` (a stamp not after the previous one).  Counters:
``messages`` (position records read), ``log_dropouts`` (the logger's own
dropouts in the file), ``file_corruption`` (pyulog detected corruption and
resynchronised; ULog carries no checksum, so corruption it did not detect
may change values: the wire schema and the checks above are what remain).
"""

from __future__ import annotations

import bisect
import contextlib
import io
import logging
import math
import re
import statistics
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from utm.bridge.msl import GeoidChoice, ellipsoid_from_msl
from utm.bridge.pacing import BatchWindow, Pacer, Retimer
from utm.bridge.publish import StatePublisher
from utm.errors import UtmError
from utm.wire import VehicleState
from utm.wire.uncertainty import h_category_from_sigma, speed_category_from_sigma, v_category_from_sigma

__all__ = [
    "GPS_MAX_AGE_US",
    "TOPICS",
    "VELOCITY_MAX_AGE_US",
    "Drop",
    "UlogDecoded",
    "UlogFileError",
    "decode_ulog",
    "default_vehicle_id",
    "load_ulog",
    "run_bridge",
]

logger = logging.getLogger(__name__)

GLOBAL: Final = "vehicle_global_position"
LOCAL: Final = "vehicle_local_position"
GPS: Final = "vehicle_gps_position"
TOPICS: Final = (GLOBAL, LOCAL, GPS)
VELOCITY_MAX_AGE_US: Final = 500_000
"""Oldest ``vehicle_local_position`` whose velocity a global position may take (µs)."""
GPS_MAX_AGE_US: Final = 2_000_000
"""Oldest GPS record whose geoid separation a global position without ``alt_ellipsoid`` may take (µs)."""


class UlogFileError(UtmError):
    """A file pyulog cannot read as ULog (bad magic, truncated definitions...)."""


@dataclass(frozen=True)
class Drop:
    """A position record the bridge refused, and why (a publisher drop reason)."""

    reason: str


@dataclass
class UlogDecoded:
    """A log's states and drops in source-time order: ``(boot_us, state or drop)``."""

    records: list[tuple[int, VehicleState | Drop]]
    stream: str | None
    counters: dict[str, int] = field(default_factory=dict)


def load_ulog(path: str | Path) -> Any:
    """The ULog at ``path`` (only :data:`TOPICS`), or :class:`UlogFileError` with pyulog's reason."""
    from pyulog import ULog

    chatter = io.StringIO()  # pyulog prints its corruption notices; they go to our log instead
    try:
        # our own file object: pyulog leaves the one it opens unclosed when it raises
        with open(path, "rb") as f, contextlib.redirect_stdout(chatter):
            ulog = ULog(f, message_name_filter_list=list(TOPICS))
    except OSError:
        raise
    except Exception as exc:  # pyulog raises assorted errors (ULogException, struct.error, ...) on bad bytes
        raise UlogFileError(f"{path}: not a readable ULog file ({type(exc).__name__}: {exc})") from exc
    for line in chatter.getvalue().splitlines():
        logger.info("pyulog: %s", line)
    return ulog


def default_vehicle_id(ulog: Any, path: str | Path) -> str:
    """``px4-<sys_uuid>`` when the log has the hardware uuid, else ``px4-<file stem>`` (key-safe)."""
    uuid = str(ulog.msg_info_dict.get("sys_uuid") or "")
    base = uuid if uuid else Path(path).stem
    return ("px4-" + re.sub(r"[^A-Za-z0-9._-]", "-", base))[:64]


def _dataset(ulog: Any, name: str) -> dict[str, list[Any]] | None:
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0 and len(d.data["timestamp"]):
            return {k: v.tolist() for k, v in d.data.items()}
    return None


def _field(data: dict[str, list[Any]], *names_scales: tuple[str, float]) -> list[float] | None:
    """The first of ``(field, scale)`` the record has, scaled to SI."""
    for name, scale in names_scales:
        if name in data:
            return [float(x) * scale for x in data[name]]
    return None


def _stamps(data: dict[str, list[Any]]) -> list[int]:
    """``timestamp_sample`` where set (the estimate's time of validity), else ``timestamp`` (µs, boot clock)."""
    ts = [int(x) for x in data["timestamp"]]
    sample = data.get("timestamp_sample")
    if sample is None:
        return ts
    return [int(s) if s else t for s, t in zip(sample, ts, strict=True)]


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def _good_fix(lat: float, lon: float) -> bool:
    return _finite(lat, lon) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and not (lat == 0.0 and lon == 0.0)


class _Gps:
    """The GPS records of a log, both field layouts, in SI units."""

    def __init__(self, data: dict[str, list[Any]]) -> None:
        self.t = [int(x) for x in data["timestamp"]]
        self.lat = _field(data, ("latitude_deg", 1.0), ("lat", 1e-7)) or []
        self.lon = _field(data, ("longitude_deg", 1.0), ("lon", 1e-7)) or []
        self.alt = _field(data, ("altitude_msl_m", 1.0), ("alt", 1e-3)) or []
        self.alt_ell = _field(data, ("altitude_ellipsoid_m", 1.0), ("alt_ellipsoid", 1e-3))
        self.utc = [int(x) for x in data.get("time_utc_usec", [0] * len(self.t))]
        n = len(self.t)
        self.fix = [int(x) for x in data.get("fix_type", [0] * n)]
        self.vel = [data.get(k, [math.nan] * n) for k in ("vel_n_m_s", "vel_e_m_s", "vel_d_m_s")]
        self.vel_valid = [bool(x) for x in data.get("vel_ned_valid", [0] * n)]
        self.eph, self.epv = data.get("eph", [math.nan] * n), data.get("epv", [math.nan] * n)
        self.s_sigma = data.get("s_variance_m_s", [math.nan] * n)

    def utc_offset_us(self) -> int | None:
        offsets = [u - t for u, t in zip(self.utc, self.t, strict=True) if u]
        return round(statistics.median(offsets)) if offsets else None

    def ellipsoid_or_drop(self, i: int, from_msl: Callable[[float, float, float], float | Drop]) -> float | Drop:
        """Record ``i``'s ellipsoid height: its own, else its MSL altitude through ``from_msl``."""
        h = self.alt_ell[i] if self.alt_ell is not None else 0.0
        if h and math.isfinite(h):
            return h
        if not math.isfinite(self.alt[i]):
            return Drop("altitude_datum")
        return from_msl(self.lat[i], self.lon[i], self.alt[i])

    def separation_m(self, t_us: int) -> float | None:
        """The receiver's own ellipsoid-minus-MSL at the latest record no older than :data:`GPS_MAX_AGE_US`."""
        if self.alt_ell is None:
            return None
        i = bisect.bisect_right(self.t, t_us) - 1
        if i < 0 or t_us - self.t[i] > GPS_MAX_AGE_US or not self.alt_ell[i]:
            return None
        sep = self.alt_ell[i] - self.alt[i]
        return sep if math.isfinite(sep) else None


class _Local:
    """``vehicle_local_position`` velocities (NED m/s) by time of validity."""

    def __init__(self, data: dict[str, list[Any]]) -> None:
        self.t = _stamps(data)
        n = len(self.t)
        self.v = [data.get(k, [math.nan] * n) for k in ("vx", "vy", "vz")]
        self.valid = [
            bool(a) and bool(b)
            for a, b in zip(data.get("v_xy_valid", [0] * n), data.get("v_z_valid", [0] * n), strict=True)
        ]
        self.evh = data.get("evh", [math.nan] * n)

    def at(self, t_us: int) -> tuple[float, float, float, float] | None:
        """``(v_north, v_east, v_down, evh)`` of the latest valid record at or before ``t_us``, if fresh."""
        i = bisect.bisect_right(self.t, t_us) - 1
        if i < 0 or t_us - self.t[i] > VELOCITY_MAX_AGE_US or not self.valid[i]:
            return None
        vn, ve, vd = (float(c[i]) for c in self.v)
        return (vn, ve, vd, float(self.evh[i])) if _finite(vn, ve, vd) else None


def _state(
    vehicle_id: str, send_us: int, lat: float, lon: float, alt: float, v_ned: Sequence[float], sig: Sequence[float]
) -> VehicleState:
    eph, epv, s_sigma = (float(x) if float(x) > 0.0 else None for x in sig)  # 0 is no figure, NaN stays unknown
    return VehicleState(
        vehicle_id=vehicle_id,
        seq=0,  # assigned by the publisher once valid
        send_time_ns=send_us * 1000,
        lat=lat,
        lon=lon,
        alt=alt,
        v_east=float(v_ned[1]),
        v_north=float(v_ned[0]),
        v_up=-float(v_ned[2]),
        accuracy_h=h_category_from_sigma(eph),
        accuracy_v=v_category_from_sigma(epv),
        speed_accuracy=speed_category_from_sigma(s_sigma),
    )


class _Out:
    """The records being built: time order enforced, MSL conversions counted."""

    def __init__(self, geoid: GeoidChoice) -> None:
        self.records: list[tuple[int, VehicleState | Drop]] = []
        self.geoid = geoid
        self.egm96 = 0
        self._last = -1
        self._last_send_ns = -1

    def add(self, t_us: int, out: VehicleState | Drop) -> None:
        """Append a record; a log stamp or a send time (the GPS's own UTC) not after the last is ``time_backwards``."""
        if t_us <= self._last:
            out = Drop("time_backwards")
        else:
            self._last = t_us
        if isinstance(out, VehicleState):
            if out.send_time_ns <= self._last_send_ns:
                out = Drop("time_backwards")
            else:
                self._last_send_ns = out.send_time_ns
        self.records.append((t_us, out))

    def from_msl(self, lat: float, lon: float, alt_msl: float) -> float | Drop:
        alt = ellipsoid_from_msl(self.geoid, lat, lon, alt_msl)
        if isinstance(alt, str):
            return Drop(alt)
        self.egm96 += 1
        return alt


def _from_global(
    out: _Out, vehicle_id: str, data: dict[str, list[Any]], local: _Local | None, gps: _Gps | None
) -> None:
    offset = gps.utc_offset_us() if gps is not None else None
    own_vel = [data[k] for k in ("vel_n", "vel_e", "vel_d")] if "vel_n" in data else None
    lat, lon = _field(data, ("lat", 1.0)) or [], _field(data, ("lon", 1.0)) or []
    alt_msl, alt_ell = _field(data, ("alt", 1.0)) or [], _field(data, ("alt_ellipsoid", 1.0))
    n = len(lat)
    eph, epv = data.get("eph", [math.nan] * n), data.get("epv", [math.nan] * n)
    for i, t in enumerate(_stamps(data)):
        if offset is None:
            out.add(t, Drop("no_utc"))
            continue
        if not _good_fix(lat[i], lon[i]):
            out.add(t, Drop("no_fix"))
            continue
        alt: float | Drop = alt_ell[i] if alt_ell is not None else math.nan
        if not isinstance(alt, Drop) and not math.isfinite(alt):
            sep = gps.separation_m(t) if gps is not None else None
            alt = alt_msl[i] + sep if sep is not None else out.from_msl(lat[i], lon[i], alt_msl[i])
        if isinstance(alt, Drop) or not math.isfinite(alt):
            out.add(t, alt if isinstance(alt, Drop) else Drop("altitude_datum"))
            continue
        v: tuple[float, float, float, float] | None
        if own_vel is not None:
            v = (float(own_vel[0][i]), float(own_vel[1][i]), float(own_vel[2][i]), math.nan)
        else:
            v = local.at(t) if local is not None else None
        if v is None or not _finite(*v[:3]):
            out.add(t, Drop("no_velocity"))
            continue
        out.add(t, _state(vehicle_id, t + offset, lat[i], lon[i], alt, v[:3], (eph[i], epv[i], v[3])))


def _from_gps(out: _Out, vehicle_id: str, gps: _Gps) -> None:
    offset = gps.utc_offset_us()
    for i, t in enumerate(gps.t):
        send = gps.utc[i] or (t + offset if offset is not None else None)
        if send is None:
            out.add(t, Drop("no_utc"))
        elif gps.fix[i] < 3 or not _good_fix(gps.lat[i], gps.lon[i]):
            out.add(t, Drop("no_fix"))
        elif not gps.vel_valid[i] or not _finite(*(float(c[i]) for c in gps.vel)):
            out.add(t, Drop("no_velocity"))
        elif isinstance(alt := gps.ellipsoid_or_drop(i, out.from_msl), Drop):
            out.add(t, alt)
        else:
            vel = [float(c[i]) for c in gps.vel]
            sig = (gps.eph[i], gps.epv[i], gps.s_sigma[i])
            out.add(t, _state(vehicle_id, send, gps.lat[i], gps.lon[i], alt, vel, sig))


def decode_ulog(ulog: Any, vehicle_id: str, geoid: GeoidChoice = None) -> UlogDecoded:
    """Map a loaded log (:func:`load_ulog`) to states and drops, in source-time order (module docstring).

    ``geoid`` converts MSL altitudes the log has no ellipsoid height for (:mod:`utm.bridge.msl`).
    """
    counters = {"log_dropouts": len(ulog.dropouts), "file_corruption": int(bool(ulog.file_corruption))}
    gps_data, global_data, local_data = _dataset(ulog, GPS), _dataset(ulog, GLOBAL), _dataset(ulog, LOCAL)
    gps = _Gps(gps_data) if gps_data is not None else None
    out = _Out(geoid)
    stream: str | None = None
    if global_data is not None:
        stream = GLOBAL
        _from_global(out, vehicle_id, global_data, _Local(local_data) if local_data is not None else None, gps)
    elif gps is not None:
        stream = GPS
        _from_gps(out, vehicle_id, gps)
    if out.egm96:
        counters["alt_from_egm96"] = out.egm96
    return UlogDecoded(out.records, stream, counters)


def run_bridge(
    decoded: UlogDecoded,
    publisher: StatePublisher,
    stop: threading.Event,
    *,
    speed: float | None = None,
    retime: bool = False,
    on_progress: Callable[[float], None] | None = None,
) -> None:
    """Publish ``decoded`` until its end or ``stop``.

    ``speed`` paces by the log's clock (``None``: fast); ``retime`` shifts the
    send times so the first state is sent now (:class:`~utm.bridge.pacing.Retimer`).
    """
    pacer = Pacer(speed, stop)
    shift = Retimer(retime)
    window = BatchWindow(publisher)
    for name, n in decoded.counters.items():
        if n:
            publisher.count(name, n)
    total = len(decoded.records)
    for i, (t_us, out) in enumerate(decoded.records):
        if not pacer.wait(t_us * 1000):
            break
        publisher.count("messages")
        if isinstance(out, Drop):
            publisher.drop(out.reason)
        else:
            window.before_publish(t_us * 1000)
            publisher.publish(shift(out), assign_seq=True)
        if on_progress is not None:
            on_progress(100.0 * (i + 1) / total)
    window.flush()
