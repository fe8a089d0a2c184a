"""Post-flight review on the page: the MCAP recordings under the data directory, replayed at a chosen pace.

A replay drives a fresh :class:`~utm.monitor.engine.MonitorEngine` with the
recorded broadcasts (their recorded receive times), so the page gets the
same kind of traffic picture as live — tracks, stale flags, radii, open
conflicts — and shows the **recorded** alerts (what the service decided)
at their recorded times.  In a recording made inside ``utm serve`` (with
:class:`utm.audit.monitor_tap.MonitorTap`) the engine takes the recorded
configuration, registry snapshots and cycle times; otherwise the default
configuration, the file's registry snapshot if it is the monitor's view,
and a cycle every 0.1 s.  For the exact check of the alerts use
``utm audit replay``; the page is for looking.

The file is read lazily in file order (:class:`mcap.reader.SeekingReader`),
so a large recording does not have to fit in memory.
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as dt
import json
import logging
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Final

import msgspec
from mcap.reader import SeekingReader
from pydantic import BaseModel, Field

from utm.audit import topics
from utm.audit.monitor_tap import META_MONITOR, monitor_config_from, service_config_from, snapshot_from_doc
from utm.audit.reading import RecordingInfo, read_info
from utm.audit.records import ClockRead, RegistryLoad
from utm.errors import DomainError, NotFoundError
from utm.monitor.config import MonitorConfig
from utm.monitor.decode import decode_samples
from utm.monitor.engine import MonitorEngine
from utm.monitor.picture import take_picture
from utm.monitor.snapshot import RegistrySnapshot
from utm.transport import Received
from utm.web.sources import Tick
from utm.wire import Alert, LinkReport, WireDecodeError, decode, decode_alert

__all__ = ["MAX_SPEED", "RecordingOut", "ReplaySource", "list_recordings", "open_replay", "resolve_recording"]

logger = logging.getLogger(__name__)

MAX_SPEED: Final = 100.0
MAX_LISTED: Final = 1000
_DEFAULT_PERIOD_S: Final = 0.1
_MAX_PAYLOAD: Final = 64 * 1024 * 1024


class RecordingOut(BaseModel):
    """One MCAP file under the data directory; ``finished`` is false for a file without summary."""

    name: str = Field(description="Path relative to the data directory; pass it as `recording` to the replay.")
    size_bytes: int
    modified_at: dt.datetime
    finished: bool
    airspace: str | None = None
    start_ns: int | None = Field(None, description="First message log time (ns since the Unix epoch).")
    end_ns: int | None = None
    messages: int | None = None
    detail: str = ""


def list_recordings(data_dir: Path) -> list[RecordingOut]:
    """Every ``*.mcap`` under ``data_dir`` (newest first, at most :data:`MAX_LISTED`)."""
    if not data_dir.is_dir():
        return []
    paths = sorted(data_dir.rglob("*.mcap"), key=lambda p: p.stat().st_mtime, reverse=True)[:MAX_LISTED]
    out = []
    for path in paths:
        st = path.stat()
        item: dict[str, Any] = {
            "name": path.relative_to(data_dir).as_posix(),
            "size_bytes": st.st_size,
            "modified_at": dt.datetime.fromtimestamp(st.st_mtime, tz=dt.UTC),
        }
        try:
            info = read_info([path])
        except DomainError as exc:
            out.append(RecordingOut(**item, finished=False, detail=str(exc)))
            continue
        out.append(
            RecordingOut(
                **item,
                finished=True,
                airspace=info.airspace,
                start_ns=info.start_ns,
                end_ns=info.end_ns,
                messages=info.messages,
            )
        )
    return out


def resolve_recording(data_dir: Path, name: str) -> Path:
    """The file ``name`` refers to, only if it is an ``.mcap`` file inside ``data_dir`` (else not found)."""
    root = data_dir.resolve()
    try:
        path = (root / name).resolve()
    except (OSError, ValueError):
        raise NotFoundError("recording", name[:200]) from None
    if path.suffix != ".mcap" or not path.is_file() or not path.is_relative_to(root):
        raise NotFoundError("recording", name[:200])
    return path


def open_replay(data_dir: Path, name: str, speed: float) -> ReplaySource:
    """A :class:`ReplaySource` of recording ``name`` (blocking: reads the file's summary)."""
    return ReplaySource(resolve_recording(data_dir, name), name, speed)


def _first_snapshot(info: RecordingInfo) -> tuple[RegistrySnapshot, str]:
    first = info.registry[0] if info.registry else {}
    vehicles = first.get("vehicles", [])
    if vehicles and all(isinstance(v, dict) and "is_uav" in v for v in vehicles):
        return snapshot_from_doc(first), ""
    return RegistrySnapshot(), "the file's registry snapshot is not the monitor's view: no radii until a registry load"


class ReplaySource:
    """A recording as a :class:`~utm.web.sources.Source`: ``speed`` recorded seconds per wall second."""

    replay = True

    def __init__(self, path: Path, name: str, speed: float) -> None:
        if not (math.isfinite(speed) and 0 < speed <= MAX_SPEED):
            raise DomainError("speed", f"must be in (0, {MAX_SPEED:g}], got {speed!r}")
        info = read_info([path])
        meta = info.extra.get(META_MONITOR)
        self.notes: list[str] = []
        if meta is not None:
            mcfg = monitor_config_from(json.loads(meta["monitor_config"]))
            scfg = service_config_from(json.loads(meta["service_config"]))
            frame, period_s, self.exact = scfg.frame, scfg.period_s, True
        else:
            if info.frame is None:
                raise DomainError("recording", "the file has neither the monitor's configuration nor an ENU origin")
            mcfg, frame, period_s, self.exact = MonitorConfig(), info.frame, _DEFAULT_PERIOD_S, False
            self.notes.append(f"no monitor configuration in the file: defaults, a cycle every {period_s:g} s")
        snapshot, note = _first_snapshot(info)
        if note:
            self.notes.append(note)
        self.name, self.info, self.frame, self.speed = name, info, frame, speed
        self.paused = False
        self.engine = MonitorEngine(mcfg, snapshot)
        self._period_ns = int(period_s * 1e9)
        self._start = info.start_ns or 0
        self._end = info.end_ns or self._start
        self._cursor = self._start
        self._next_cycle = self._start + self._period_ns
        self._samples: list[Received] = []
        self._stack = contextlib.ExitStack()
        stream = self._stack.enter_context(open(path, "rb"))  # noqa: SIM115 - closed by close()
        self._messages: Iterator[tuple[str, bytes, int]] = (
            (c.topic, m.data, m.log_time) for _, c, m in SeekingReader(stream).iter_messages(log_time_order=False)
        )
        self._ahead: tuple[str, bytes, int] | None = None
        self._done = False
        self._next_wall = 0.0

    def describe(self) -> dict[str, Any]:
        f = self.frame
        return {
            "kind": "replay",
            "recording": self.name,
            "airspace": self.info.airspace,
            "origin": {"lat0": f.lat0, "lon0": f.lon0, "alt0": f.alt0},
            "start_ns": self._start,
            "end_ns": self._end,
            "speed": self.speed,
            "exact_cycles": self.exact,
            "notes": self.notes,
        }

    def control(self, message: dict[str, Any]) -> None:
        if message.get("type") == "speed":
            x = message.get("x")
            if isinstance(x, int | float) and math.isfinite(x) and 0 < x <= MAX_SPEED:
                self.speed = float(x)
        elif message.get("type") == "pause":
            self.paused = bool(message.get("paused", True))

    async def tick(self, period_s: float) -> Tick:
        loop = asyncio.get_running_loop()
        now = loop.time()
        self._next_wall = max(self._next_wall + period_s, now) if self._next_wall else now
        await asyncio.sleep(max(0.0, self._next_wall - now))
        if self.paused:
            return Tick(picture=None)
        return await asyncio.to_thread(self.advance, int(period_s * self.speed * 1e9))

    def advance(self, dt_ns: int) -> Tick:
        """Consume the recording up to ``dt_ns`` past the cursor; the picture at the new cursor."""
        target = self._cursor + max(0, dt_ns)
        alerts: list[Alert] = []
        links: list[LinkReport] = []
        while not self._done:
            msg = self._ahead if self._ahead is not None else next(self._messages, None)
            self._ahead = None
            if msg is None:
                self._done = True
                break
            topic, data, log_ns = msg
            if log_ns > target:
                self._ahead = msg
                break
            if not self.exact:
                self._grid_cycles(log_ns)
            self._consume(topic, data, log_ns, alerts, links)
        if self._done:
            target = max(target, self._end)
        if not self.exact:
            self._grid_cycles(target)
        self._cursor = target
        return Tick(picture=take_picture(self.engine, target), alerts=alerts, links=links, ended=self._done)

    def _grid_cycles(self, until_ns: int) -> None:
        while self._next_cycle < until_ns:
            self._cycle(self._next_cycle)
            self._next_cycle += self._period_ns

    def _cycle(self, at_ns: int) -> None:
        decoded = decode_samples(self._samples, self.frame, max_bytes=_MAX_PAYLOAD)
        self._samples = []
        for r in decoded.rejections:
            self.engine.count_rejection(r.kind, r.vehicle_id, r.seq, r.recv_ns, r.detail)
        self.engine.ingest(decoded.observations)
        self.engine.evaluate(at_ns)

    def _consume(self, topic: str, data: bytes, log_ns: int, alerts: list[Alert], links: list[LinkReport]) -> None:
        kind = topics.kind_of(topic)
        try:
            if kind in ("state", "batch"):
                self._samples.append(Received(topics.current_key(topic), data, log_ns))
            elif kind == "alerts":
                alerts.append(decode_alert(data))
            elif kind == "links":
                links.append(decode(data, LinkReport))
            elif kind == "audit/clock" and self.exact:
                self._cycle(msgspec.json.decode(data, type=ClockRead).at_ns)
            elif kind == "audit/registry":
                load = msgspec.json.decode(data, type=RegistryLoad)
                self.engine.load_snapshot(snapshot_from_doc(load.snapshot))
        except (WireDecodeError, msgspec.DecodeError, msgspec.ValidationError, KeyError, TypeError) as exc:
            logger.debug("replay %s: skipping an undecodable %s message: %s", self.name, kind, exc)

    def close(self) -> None:
        self._stack.close()
