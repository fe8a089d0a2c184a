"""``utm audit replay``: drive a fresh monitor through a recording and check it reaches the same alerts.

**Exact mode** (a recording made with :class:`~utm.audit.monitor_tap.MonitorTap`,
i.e. inside ``utm serve``): the file holds every clock read of the live
monitor, the broadcasts it drained before each read in the order it
ingested them, every registry snapshot it loaded, and its configuration.
A fresh :class:`utm.monitor.service.Monitor` (new engine, in-memory bus,
static registry) is given the recorded clock values as its clock and the
recorded broadcasts, with their receive times, cycle by cycle; since the
engine is deterministic its alerts must equal the recorded ones field for
field (ids included).

**Approximate mode** (no clock records, e.g. a standalone ``utm record``):
cycles are placed every ``period_s`` from the first broadcast, each
ingesting what was received by then; alerts are matched by kind and pair
within two periods.  Differences are reported, never hidden.
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
from mcap.reader import SeekingReader

from utm.audit import topics
from utm.audit.monitor_tap import META_MONITOR, monitor_config_from, service_config_from, snapshot_from_doc
from utm.audit.reading import RecordingInfo, read_info
from utm.audit.records import ClockRead, RegistryLoad
from utm.errors import DomainError
from utm.monitor.config import MonitorConfig
from utm.monitor.engine import MonitorEngine
from utm.monitor.registry_source import StaticRegistry
from utm.monitor.service import Monitor, ServiceConfig
from utm.monitor.snapshot import RegistrySnapshot
from utm.transport import InMemoryBus, PayloadPublisher
from utm.wire import Alert, decode_alert

__all__ = ["ReplayResult", "replay"]

log = logging.getLogger(__name__)

_SAMPLE_KINDS = frozenset({"state", "batch"})


@dataclass
class ReplayResult:
    """Outcome of a replay; ``ok`` when every recorded alert was reproduced and nothing else was."""

    mode: str
    cycles: int
    samples: int
    recorded: int
    replayed: int
    matched: int
    missing: list[Alert] = field(default_factory=list)
    extra: list[Alert] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.missing and not self.extra

    def to_dict(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "ok": self.ok,
            "cycles": self.cycles,
            "samples": self.samples,
            "recorded": self.recorded,
            "replayed": self.replayed,
            "matched": self.matched,
            "missing": [msgspec.to_builtins(a) for a in self.missing],
            "extra": [msgspec.to_builtins(a) for a in self.extra],
            "notes": self.notes,
        }


@dataclass
class _Step:
    at_ns: int
    samples: list[tuple[str, bytes, int]]
    snapshot: RegistrySnapshot | None = None


@dataclass
class _Recording:
    steps: list[_Step]
    loose_samples: list[tuple[str, bytes, int]]
    alerts: list[Alert]
    notes: list[str]


def _file_order(files: Sequence[Path]) -> Iterator[tuple[str, bytes, int]]:
    with ExitStack() as stack:
        for path in files:
            f = stack.enter_context(open(path, "rb"))
            for _, channel, message in SeekingReader(f).iter_messages(log_time_order=False):
                yield channel.topic, message.data, message.log_time


def _read(files: Sequence[Path]) -> _Recording:
    steps: list[_Step] = []
    pending: list[tuple[str, bytes, int]] = []
    alerts: list[Alert] = []
    notes: list[str] = []
    for topic, data, log_ns in _file_order(files):
        kind = topics.kind_of(topic)
        if kind in _SAMPLE_KINDS:
            pending.append((topic, data, log_ns))
        elif kind == "audit/clock":
            read = msgspec.json.decode(data, type=ClockRead)
            if not steps and read.index != 0:
                notes.append(f"the recording begins at monitor clock read #{read.index}, not at its start")
            if read.samples != len(pending):
                notes.append(f"cycle at {read.at_ns}: monitor drained {read.samples} samples, file has {len(pending)}")
            if read.samples_dropped:
                notes.append(f"cycle at {read.at_ns}: {read.samples_dropped} samples were not recorded (queue full)")
            steps.append(_Step(read.at_ns, pending))
            pending = []
        elif kind == "audit/registry":
            load = msgspec.json.decode(data, type=RegistryLoad)
            target = next((s for s in reversed(steps) if s.at_ns == load.now_ns), None)
            if target is None:
                notes.append(f"registry load at {load.now_ns} matches no clock read")
            else:
                target.snapshot = snapshot_from_doc(load.snapshot)
        elif kind == "alerts":
            alerts.append(decode_alert(data))
    return _Recording(steps, pending, alerts, notes)


def _configs(info: RecordingInfo, period_s: float) -> tuple[MonitorConfig, ServiceConfig, list[str]]:
    meta = info.extra.get(META_MONITOR)
    if meta is not None:
        return (
            monitor_config_from(json.loads(meta["monitor_config"])),
            service_config_from(json.loads(meta["service_config"])),
            [],
        )
    if info.frame is None:
        raise DomainError("file", "the recording has neither the monitor's configuration nor an ENU origin")
    note = "no utm.monitor metadata: default monitor configuration"
    return MonitorConfig(), ServiceConfig(airspace=info.airspace, frame=info.frame, period_s=period_s), [note]


def _initial_snapshot(info: RecordingInfo) -> RegistrySnapshot:
    first = info.registry[0] if info.registry else {}
    vehicles = first.get("vehicles", [])
    if vehicles and not all(isinstance(v, dict) and "is_uav" in v for v in vehicles):
        raise DomainError(
            "file",
            "the registry snapshot in this file is not the monitor's view (vehicle parameters); "
            "replay needs a recording made inside `utm serve`",
        )
    return snapshot_from_doc(first)


class _Clock:
    def __init__(self, values: Sequence[int]) -> None:
        self._values = iter(values)
        self.last = 0

    def __call__(self) -> int:
        self.last = next(self._values)
        return self.last


def _drive(mcfg: MonitorConfig, scfg: ServiceConfig, first: RegistrySnapshot, steps: Sequence[_Step]) -> list[Alert]:
    recv = [0]
    bus = InMemoryBus(clock_ns=lambda: recv[0])
    registry = StaticRegistry(steps[0].snapshot or first)
    monitor = Monitor(MonitorEngine(mcfg), bus, registry, scfg, clock_ns=_Clock([s.at_ns for s in steps]))
    publishers: dict[str, PayloadPublisher] = {}
    out: list[Alert] = []
    monitor.start(thread=False)
    try:
        for step in steps[1:]:
            for recorded_key, payload, recv_ns in step.samples:
                key = topics.current_key(recorded_key)
                pub = publishers.get(key)
                if pub is None:
                    pub = publishers[key] = bus.publisher(key)
                recv[0] = recv_ns
                pub.put(payload)
            if step.snapshot is not None:
                registry.snapshot = step.snapshot
            out.extend(monitor.step())
    finally:
        monitor.stop()
    return out


def _grid_steps(samples: list[tuple[str, bytes, int]], alerts: Sequence[Alert], period_s: float) -> list[_Step]:
    if not samples:
        return []
    period = int(period_s * 1e9)
    samples = sorted(samples, key=lambda s: s[2])
    t = samples[0][2]
    end = max(samples[-1][2], max((a.eval_time_ns for a in alerts), default=0)) + period
    steps = [_Step(t, [])]
    i = 0
    while t <= end:
        t += period
        j = i
        while j < len(samples) and samples[j][2] <= t:
            j += 1
        steps.append(_Step(t, samples[i:j]))
        i = j
    return steps


def _key(a: Alert) -> bytes:
    return msgspec.json.encode(a)


def _compare_exact(recorded: list[Alert], replayed: list[Alert]) -> tuple[int, list[Alert], list[Alert]]:
    """Multiset comparison of whole alerts (every field, ids included)."""

    def unmatched(items: list[Alert], against: list[Alert]) -> list[Alert]:
        left = Counter(_key(a) for a in against)
        out = []
        for a in items:
            k = _key(a)
            if left[k] > 0:
                left[k] -= 1
            else:
                out.append(a)
        return out

    missing = unmatched(recorded, replayed)
    extra = unmatched(replayed, recorded)
    return len(recorded) - len(missing), missing, extra


def _compare_near(recorded: list[Alert], replayed: list[Alert], tol_ns: int) -> tuple[int, list[Alert], list[Alert]]:
    unused = list(replayed)
    matched = 0
    missing = []
    for a in recorded:
        best = None
        for k, b in enumerate(unused):
            same = (a.kind, a.ownship_id, a.obstacle_id, a.assumption) == (
                b.kind,
                b.ownship_id,
                b.obstacle_id,
                b.assumption,
            )
            if same and abs(a.eval_time_ns - b.eval_time_ns) <= tol_ns:
                best = k
                break
        if best is None:
            missing.append(a)
        else:
            unused.pop(best)
            matched += 1
    return matched, missing, unused


def replay(files: Sequence[Path], *, period_s: float = 0.1) -> ReplayResult:
    """Replay ``files`` (one recording) through a fresh monitor; see the module docstring."""
    info = read_info(files)
    mcfg, scfg, notes = _configs(info, period_s)
    first = _initial_snapshot(info)
    rec = _read(files)
    notes += rec.notes
    if rec.steps:
        mode = "exact" if not rec.notes else "exact (recording incomplete: see notes)"
        steps = rec.steps
        if rec.loose_samples:
            notes.append(f"{len(rec.loose_samples)} samples after the last clock read were not ingested live either")
    else:
        mode = "approximate"
        notes.append(f"no monitor clock records: cycles placed every {scfg.period_s} s from the first broadcast")
        steps = _grid_steps(rec.loose_samples, rec.alerts, scfg.period_s)
    replayed = _drive(mcfg, scfg, first, steps) if steps else []
    if mode == "approximate":
        matched, missing, extra = _compare_near(rec.alerts, replayed, int(2 * scfg.period_s * 1e9))
    else:
        matched, missing, extra = _compare_exact(rec.alerts, replayed)
    return ReplayResult(
        mode=mode,
        cycles=max(0, len(steps) - 1),
        samples=sum(len(s.samples) for s in steps),
        recorded=len(rec.alerts),
        replayed=len(replayed),
        matched=matched,
        missing=missing,
        extra=extra,
        notes=notes,
    )
