"""Where the MAVLink bridge's messages come from: ``.tlog`` files, UDP datagrams, other pymavlink links.

Every source yields ``(message, receive_ns)``: a pymavlink message (``BAD_DATA`` and ``UNKNOWN_*``
included, so the bridge can count them), ``None`` when pymavlink raised on bytes it could not frame, or
:data:`TRUNCATED` for bytes after the last whole frame of a datagram.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any, Final

__all__ = ["DIALECT", "TRUNCATED", "MavutilSource", "Source", "TlogSource", "UdpSource", "open_source"]

logger = logging.getLogger(__name__)

DIALECT: Final = "ardupilotmega"
"""pymavlink dialect: ArduPilot's, a superset of ``common`` (so PX4 and ArduPilot messages both decode)."""

TRUNCATED: Final = object()
"""Marker a source yields for bytes after the last whole frame of a datagram."""

_mavutil_lock = threading.Lock()


def _mavutil() -> Any:
    """pymavlink's ``mavutil`` set to the MAVLink 2 parser (which also reads MAVLink 1 frames)."""
    with _mavutil_lock:
        os.environ.setdefault("MAVLINK20", "1")  # mavutil chooses its parser from this variable
        from pymavlink import mavutil

        mavutil.set_dialect(DIALECT)
        return mavutil


class TlogSource:
    """A ``.tlog`` file through pymavlink's streaming reader (every bad frame comes back as ``BAD_DATA``).

    Not mavutil's default ``mavmmaplog``, whose index skips bad bytes without a word.  Time stamps are the
    tlog's (receive times of the ground station that wrote it).
    """

    live = False

    def __init__(self, path: str) -> None:
        self._conn = _mavutil().mavlogfile(path, robust_parsing=True)

    @property
    def percent(self) -> float:
        return float(self._conn.percent)

    def messages(self, stop: threading.Event) -> Iterator[tuple[Any, int]]:
        while not stop.is_set():
            try:
                msg = self._conn.recv_msg()
            except Exception as exc:  # pymavlink raises assorted errors on bytes it cannot frame
                logger.debug("pymavlink refused input: %s", exc)
                yield None, 0
                continue
            if msg is None:
                return
            yield msg, int(msg._timestamp * 1e9)

    def close(self) -> None:
        self._conn.close()


class UdpSource:
    """MAVLink over UDP (``udpin:HOST:PORT``): one pymavlink parser per datagram.

    A datagram is a unit on the wire, so bad bytes in one never swallow the
    frames of the next (pymavlink's stream parser skips a failed frame whole);
    bytes left in a datagram after its last frame are dropped as ``truncated``.
    """

    live = True
    percent = 0.0

    def __init__(self, host: str, port: int) -> None:
        self._dialect = _mavutil().mavlink
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.settimeout(0.2)

    def messages(self, stop: threading.Event) -> Iterator[tuple[Any, int]]:
        while not stop.is_set():
            try:
                datagram = self._sock.recv(65536)
            except TimeoutError:
                continue
            receive_ns = time.time_ns()
            parser = self._dialect.MAVLink(None)
            parser.robust_parsing = True
            try:
                msgs = parser.parse_buffer(datagram) or []
            except Exception as exc:
                logger.debug("pymavlink refused a datagram: %s", exc)
                yield None, receive_ns
                continue
            for msg in msgs:
                yield msg, receive_ns
            if parser.buf_len() > 0:
                yield TRUNCATED, receive_ns

    def close(self) -> None:
        self._sock.close()


class MavutilSource:
    """Any other pymavlink connection string (``tcp:HOST:PORT``, a serial device): receive times are ours."""

    live = True
    percent = 0.0

    def __init__(self, device: str) -> None:
        self._conn = _mavutil().mavlink_connection(device, dialect=DIALECT, robust_parsing=True)

    def messages(self, stop: threading.Event) -> Iterator[tuple[Any, int]]:
        while not stop.is_set():
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.2)
            except Exception as exc:
                logger.debug("pymavlink refused input: %s", exc)
                yield None, time.time_ns()
                continue
            if msg is not None:
                yield msg, time.time_ns()

    def close(self) -> None:
        self._conn.close()


Source = TlogSource | UdpSource | MavutilSource


def open_source(source: str) -> Source:
    """A ``.tlog`` path, ``udpin:HOST:PORT``, or another pymavlink connection string."""
    if os.path.isfile(source):
        return TlogSource(source)
    if source.startswith("udpin:"):
        host, _, port = source[len("udpin:") :].rpartition(":")
        return UdpSource(host or "127.0.0.1", int(port))
    return MavutilSource(source)
