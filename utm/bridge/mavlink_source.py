"""Where the MAVLink bridge's messages come from: ``.tlog`` files, UDP datagrams, other pymavlink links.

Every source yields ``(message, receive_ns)``: a pymavlink message (``BAD_DATA`` and ``UNKNOWN_*``
included, so the bridge can count them), ``None`` when pymavlink raised on bytes it could not frame,
:data:`TRUNCATED` for bytes after the last whole frame of a datagram, or :data:`IDLE` when a live source
had nothing for a moment (the bridge flushes a fleet batch then).
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any, Final

__all__ = [
    "DIALECT",
    "IDLE",
    "TRUNCATED",
    "MavutilSource",
    "Source",
    "TcpSource",
    "TlogSource",
    "UdpSource",
    "open_source",
]

logger = logging.getLogger(__name__)

DIALECT: Final = "ardupilotmega"
"""pymavlink dialect: ArduPilot's, a superset of ``common`` (so PX4 and ArduPilot messages both decode)."""

TRUNCATED: Final = object()
"""Marker a source yields for bytes after the last whole frame of a datagram."""
IDLE: Final = object()
"""Marker a live source yields when nothing arrived for :data:`POLL_S`."""
POLL_S: Final = 0.2
"""How long a live source waits for bytes before it yields :data:`IDLE` (and checks for a stop)."""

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
        self._sock.settimeout(POLL_S)

    def messages(self, stop: threading.Event) -> Iterator[tuple[Any, int]]:
        while not stop.is_set():
            try:
                datagram = self._sock.recv(65536)
            except TimeoutError:
                yield IDLE, time.time_ns()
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


class TcpSource:
    """MAVLink over TCP as a client (``tcp:HOST:PORT``, e.g. ArduPilot SITL's 5760): one pymavlink stream parser.

    A byte stream has no datagram boundaries, so one parser reads it all (on a
    bad frame pymavlink skips that frame's declared length: a false frame start
    can cost the good frames in those bytes, never decode wrong ones).  Our own
    socket rather than mavutil's ``mavtcp``, which prints and spins on EOF: here
    the peer closing is counted (``disconnects``) and the source reconnects
    every :data:`POLL_S` until a stop, with a fresh parser.  The first connect
    must succeed (a clear error otherwise).
    """

    live = True
    percent = 0.0

    def __init__(self, host: str, port: int, *, connect_timeout_s: float = 5.0) -> None:
        self._dialect = _mavutil().mavlink
        self._addr = (host, port)
        self.disconnects = 0
        self._sock: socket.socket | None = self._connect(connect_timeout_s)

    def _connect(self, timeout_s: float = 1.0) -> socket.socket:
        """Connect (a reconnect waits at most 1 s, so a stop request is seen soon)."""
        sock = socket.create_connection(self._addr, timeout=timeout_s)
        sock.settimeout(POLL_S)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return sock

    def _parser(self) -> Any:
        parser = self._dialect.MAVLink(None)
        parser.robust_parsing = True
        return parser

    def messages(self, stop: threading.Event) -> Iterator[tuple[Any, int]]:
        parser = self._parser()
        while not stop.is_set():
            if self._sock is None:
                try:
                    self._sock = self._connect()
                    parser = self._parser()
                except OSError:
                    stop.wait(POLL_S)
                    yield IDLE, time.time_ns()
                    continue
            try:
                chunk = self._sock.recv(65536)
            except TimeoutError:
                yield IDLE, time.time_ns()
                continue
            except OSError:
                chunk = b""
            if not chunk:  # the peer closed (or reset) the connection
                self._sock.close()
                self._sock = None
                self.disconnects += 1
                if parser.buf_len() > 0:
                    yield TRUNCATED, time.time_ns()
                continue
            receive_ns = time.time_ns()
            try:
                msgs = parser.parse_buffer(chunk) or []
            except Exception as exc:
                logger.debug("pymavlink refused bytes: %s", exc)
                yield None, receive_ns
                continue
            for msg in msgs:
                yield msg, receive_ns

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class MavutilSource:
    """Any other pymavlink connection string (a serial device, ``tcpin:``...; not tested): receive times are ours."""

    live = True
    percent = 0.0

    def __init__(self, device: str) -> None:
        self._conn = _mavutil().mavlink_connection(device, dialect=DIALECT, robust_parsing=True)

    def messages(self, stop: threading.Event) -> Iterator[tuple[Any, int]]:
        while not stop.is_set():
            try:
                msg = self._conn.recv_match(blocking=True, timeout=POLL_S)
            except Exception as exc:
                logger.debug("pymavlink refused input: %s", exc)
                yield None, time.time_ns()
                continue
            yield (msg if msg is not None else IDLE), time.time_ns()

    def close(self) -> None:
        self._conn.close()


Source = TlogSource | UdpSource | TcpSource | MavutilSource


def open_source(source: str) -> Source:
    """A ``.tlog`` path, ``udpin:HOST:PORT``, ``tcp:HOST:PORT``, or another pymavlink connection string."""
    if os.path.isfile(source):
        return TlogSource(source)
    for scheme, kind in (("udpin:", UdpSource), ("tcp:", TcpSource)):
        if source.startswith(scheme):
            host, _, port = source[len(scheme) :].rpartition(":")
            return kind(host or "127.0.0.1", int(port))
    if source.endswith(".tlog") or (os.sep in source and not os.path.exists(source)):
        raise FileNotFoundError(f"{source}: no such .tlog file or device")
    try:
        return MavutilSource(source)
    except ImportError as exc:  # pymavlink opens a serial device with pyserial, an optional dependency
        raise ValueError(f"{source}: a serial device needs pyserial, which is not installed ({exc})") from None
