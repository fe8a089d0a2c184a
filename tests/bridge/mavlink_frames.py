"""MAVLink frames made by pymavlink's own encoder, and ``.tlog`` files of them (8-byte big-endian µs + frame)."""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mav2
from pymavlink.dialects.v20 import storm32

T0_US = 1_790_000_000_000_000


def encoder(sysid: int = 7, dialect: Any = mav2) -> Any:
    return dialect.MAVLink(None, srcSystem=sysid, srcComponent=1)


def gps(t_us: int, *, fix: int = 3, alt_ellipsoid: int = 548_000, h_acc: int = 800) -> Any:
    return mav2.MAVLink_gps_raw_int_message(
        t_us, fix, 473_977_000, 85_456_000, 500_000, 100, 100, 50, 0, 12,
        alt_ellipsoid=alt_ellipsoid, h_acc=h_acc, v_acc=1500, vel_acc=200,
    )  # fmt: skip


def gpi(boot_ms: int) -> Any:
    return mav2.MAVLink_global_position_int_message(
        boot_ms, 473_977_000, 85_456_000, 500_100, 20_000, 150, -250, -30, 9000
    )


def system_time(unix_us: int, boot_ms: int) -> Any:
    return mav2.MAVLink_system_time_message(unix_us, boot_ms)


def unknown_frame(sysid: int = 7) -> bytes:
    """A valid frame of a message that ``ardupilotmega`` does not know (storm32 dialect, id 60010)."""
    msg = storm32.MAVLink_storm32_gimbal_manager_information_message(1, 0, 0, -1, 1, -1, 1, -1, 1)
    return bytes(msg.pack(encoder(sysid, storm32)))


def frame(enc: Any, msg: Any) -> bytes:
    """``msg`` packed as ``MAVLink.send`` would: the link's next sequence number, then +1 (``pack`` alone does not)."""
    buf = bytes(msg.pack(enc))
    enc.seq = (enc.seq + 1) % 256
    return buf


def flight(n: int, *, sysid: int = 7, with_time: bool = True, **gps_kw: Any) -> list[tuple[int, bytes]]:
    """``n`` rounds of GPS_RAW_INT + GLOBAL_POSITION_INT at 10 Hz (and one SYSTEM_TIME first), numbered frames."""
    enc = encoder(sysid)
    out: list[tuple[int, bytes]] = []
    if with_time:
        out.append((T0_US, frame(enc, system_time(T0_US, 1000))))
    for i in range(n):
        t = T0_US + 100_000 * i
        out.append((t, frame(enc, gps(t, **gps_kw))))
        out.append((t, frame(enc, gpi(1000 + 100 * i))))
    return out


def write_tlog(path: Path, frames: list[tuple[int, bytes]]) -> Path:
    path.write_bytes(b"".join(struct.pack(">Q", t) + buf for t, buf in frames))
    return path


def utm_position(t_us: int, *, flags: int = 1 | 2 | 4 | 8 | 16 | 32 | 64, alt: int = 560_000) -> Any:
    """PX4's UTM_GLOBAL_POSITION (altitude already WGS84 ellipsoid, mm)."""
    return mav2.MAVLink_utm_global_position_message(
        t_us, b"UAS-1234".ljust(18, b"\0"), 473_978_000, 85_457_000, alt, 30_000, -100, 400, 50,
        1200, 2500, 300, 0, 0, 0, 100, 3, flags,
    )  # fmt: skip


def odid_location(
    timestamp: float, *, mac: bytes = b"", alt_geo: float = 520.0, direction: int = 9000, h_acc: int = 10
) -> Any:
    """OPEN_DRONE_ID_LOCATION: airborne, track ``direction`` cdeg at 5 m/s, climbing 1 m/s."""
    return mav2.MAVLink_open_drone_id_location_message(
        0, 0, list(mac.ljust(20, b"\0")), 2, direction, 500, 100, 473_979_000, 85_458_000, 480.0, alt_geo,
        0, 40.0, h_acc, 4, 3, 3, timestamp, 1,
    )  # fmt: skip
