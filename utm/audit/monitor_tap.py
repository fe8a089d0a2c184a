"""Recording the in-process monitor (``utm serve``) so that a replay can drive a fresh one through the same cycles.

:class:`MonitorTap` wires a :class:`~utm.audit.recorder.Recorder` to a
:class:`utm.monitor.service.Monitor` without ever blocking it:

- the monitor's **clock** is wrapped: at each read (one per cycle, one at
  start) the broadcasts the monitor has just drained are moved from its
  ``samples`` feed into the recorder's queue, in ingestion order, followed
  by a :class:`~utm.audit.records.ClockRead` with the value read;
- the **registry** port is wrapped: every snapshot that differs from the
  previous one is recorded as a :class:`~utm.audit.records.RegistryLoad`;
- the ``alerts``, ``rejections`` and ``link_reports`` feeds are drained by
  the recorder's writer thread.

Use::

    tap = MonitorTap(airspace)
    recorder = Recorder(cfg, snapshot=tap.snapshot, metadata=tap.metadata(engine.config, service_config))
    tap.bind(recorder)
    monitor = Monitor(engine, bus, tap.registry(registry), service_config, clock_ns=tap.clock(time.time_ns))
    tap.attach(monitor)
    recorder.start(); monitor.start()
"""

from __future__ import annotations

import collections
import dataclasses
import json
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import msgspec

from utm.audit import topics
from utm.audit.recorder import Recorder
from utm.audit.records import ClockRead, RegistryLoad
from utm.monitor.config import Airspace, MonitorConfig
from utm.monitor.decode import StampedBatch
from utm.monitor.hooks import Feed
from utm.monitor.linkcheck import LinkReportRecord
from utm.monitor.registry_source import RegistryPort
from utm.monitor.service import Monitor, ServiceConfig
from utm.monitor.snapshot import CertificateRecord, RegistrySnapshot, VehicleParams
from utm.wire import Alert, LinkReport, Rejection, encode, keys
from utm.wire.geodesy import EnuFrame

__all__ = [
    "META_MONITOR",
    "MonitorTap",
    "monitor_config_from",
    "service_config_from",
    "snapshot_from_doc",
    "snapshot_to_doc",
]

log = logging.getLogger(__name__)

META_MONITOR = "utm.monitor"
_UNKNOWN_OPERATOR = "unknown"
"""Operator chunk of an alert/link topic whose vehicle's operator the monitor does not know (not expected)."""
_FEED_CAPACITY = 1_000_000


def snapshot_to_doc(snap: RegistrySnapshot) -> dict[str, Any]:
    """The monitor's registry snapshot as JSON-ready ``{"vehicles", "certificates", "links", "version"}``."""
    vehicles = [dataclasses.asdict(v) for v in snap.vehicles]
    links = [
        {k: v[k] for k in ("vehicle_id", "T_s", "tau_dm", "theta_m", "b_o", "v_bo")} | {"origin": "declared"}
        for v in vehicles
        if v.get("T_s") is not None
    ]
    return {
        "vehicles": vehicles,
        "certificates": [dataclasses.asdict(c) for c in snap.certificates],
        "links": links,
        "version": snap.version,
        "source": "monitor registry snapshot",
    }


def snapshot_from_doc(doc: Mapping[str, Any]) -> RegistrySnapshot:
    """Inverse of :func:`snapshot_to_doc` (unknown keys are ignored)."""
    vf = {f.name for f in dataclasses.fields(VehicleParams)}
    cf = {f.name for f in dataclasses.fields(CertificateRecord)}
    vehicles = tuple(VehicleParams(**{k: v for k, v in d.items() if k in vf}) for d in doc.get("vehicles", []))
    certs = tuple(CertificateRecord(**{k: v for k, v in d.items() if k in cf}) for d in doc.get("certificates", []))
    return RegistrySnapshot(vehicles=vehicles, certificates=certs, version=str(doc.get("version", "")))


def _config_doc(obj: Any) -> Any:
    if isinstance(obj, EnuFrame):
        return {"lat0": obj.lat0, "lon0": obj.lon0, "alt0": obj.alt0}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _config_doc(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [_config_doc(x) for x in obj]
    if isinstance(obj, int | float | str | bool) or obj is None:
        return obj
    return str(obj)


def monitor_config_from(doc: Mapping[str, Any]) -> MonitorConfig:
    """A :class:`MonitorConfig` from its recorded JSON form."""
    d = dict(doc)
    air = d.pop("airspace", None)
    if isinstance(air, Mapping):
        air_args: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in air.items()}
        d["airspace"] = Airspace(**air_args)
    # recordings made before the held-age threshold existed judged with the fixed radius: replay them so
    d.setdefault("threshold", "fixed")
    # ... and before the plausibility gate (key space v2) accepted any position: replay them so
    d.setdefault("plausibility", False)
    names = {f.name for f in dataclasses.fields(MonitorConfig)}
    return MonitorConfig(**{k: v for k, v in d.items() if k in names})


def service_config_from(doc: Mapping[str, Any]) -> ServiceConfig:
    """A :class:`ServiceConfig` from its recorded JSON form (no state file: a replay starts fresh)."""
    d = dict(doc)
    frame = d.pop("frame")
    d["frame"] = EnuFrame(frame["lat0"], frame["lon0"], frame["alt0"])
    d["state_file"] = None
    names = {f.name for f in dataclasses.fields(ServiceConfig)}
    return ServiceConfig(**{k: v for k, v in d.items() if k in names})


class _RecordingRegistry:
    def __init__(self, inner: RegistryPort, tap: MonitorTap) -> None:
        self._inner = inner
        self._tap = tap
        self._last: RegistrySnapshot | None = None

    def load(self, now_ns: int) -> RegistrySnapshot:
        snap = self._inner.load(now_ns)
        if snap != self._last:
            self._last = snap
            self._tap.on_registry_load(now_ns, snap)
        return snap

    def record_links(self, reports: Sequence[LinkReportRecord], source: str) -> int:
        return self._inner.record_links(reports, source)


class MonitorTap:
    """Connects one monitor to one recorder (see the module docstring for the wiring)."""

    def __init__(self, airspace: str) -> None:
        self.airspace = airspace
        self.recorder: Recorder | None = None
        self._recorder: Recorder | None = None
        self._samples: Feed[StampedBatch] | None = None
        self._alerts: Feed[Alert] | None = None
        self._rejections: Feed[Rejection] | None = None
        self._links: Feed[LinkReport] | None = None
        self._samples_dropped = 0
        self._reads = 0
        self._snapshot: RegistrySnapshot | None = None
        self._loads: collections.deque[tuple[int, RegistrySnapshot]] = collections.deque()  # for the writer thread
        self._clock_topic = topics.audit_topic(airspace, topics.CLOCK)
        self._registry_topic = topics.audit_topic(airspace, topics.REGISTRY)
        self._rejection_topic = topics.audit_topic(airspace, topics.REJECTIONS)
        self._operator_of: Callable[[str], str | None] = lambda _vehicle_id: None

    # -- wrappers handed to the Monitor --------------------------------------------------

    def clock(self, inner: Callable[[], int] = time.time_ns) -> Callable[[], int]:
        """The monitor's clock, recording each read with the samples drained before it."""

        def read() -> int:
            now = inner()
            self.on_clock_read(now)
            return now

        return read

    def registry(self, inner: RegistryPort) -> RegistryPort:
        """The monitor's registry port, recording each changed snapshot."""
        return _RecordingRegistry(inner, self)

    def bind(self, recorder: Recorder) -> None:
        """Record into ``recorder`` (before it starts): its writer thread drains the monitor's output feeds."""
        self._recorder = self.recorder = recorder
        recorder.add_source(self._poll_outputs)

    def attach(self, monitor: Monitor, capacity: int = _FEED_CAPACITY) -> None:
        """Attach the recorder's feeds to ``monitor`` (before it starts)."""
        self._samples = monitor.samples.attach("audit", capacity)
        self._alerts = monitor.alerts.attach("audit", capacity)
        self._rejections = monitor.rejections.attach("audit", capacity)
        self._links = monitor.link_reports.attach("audit", capacity)
        self._operator_of = monitor.engine.operator_of

    def metadata(self, engine_config: MonitorConfig, service_config: ServiceConfig) -> dict[str, dict[str, str]]:
        """The ``utm.monitor`` metadata record: both configurations, so a replay builds the same monitor."""
        return {
            META_MONITOR: {
                "monitor_config": json.dumps(_config_doc(engine_config), sort_keys=True),
                "service_config": json.dumps(_config_doc(service_config), sort_keys=True),
                "clock": "every monitor clock read is recorded on the audit/clock topic",
            }
        }

    def snapshot(self) -> dict[str, Any]:
        """The registry snapshot for a new file: the monitor's latest loaded view (empty before its first load)."""
        snap = self._snapshot if self._snapshot is not None else RegistrySnapshot()
        return snapshot_to_doc(snap)

    # -- callbacks (monitor thread) ---------------------------------------------------------

    def on_clock_read(self, now_ns: int) -> None:
        rec, feed = self._recorder, self._samples
        if rec is None or feed is None:
            return
        samples = refused = 0
        for batch in feed.drain():  # at most one: the cycle that just drained its subscriptions
            # the monitor decoded each sample's send time already: the recorder does not parse it again
            samples += len(batch.received)
            refused += len(batch.received) - rec.record_received(batch.received, batch.send_ns)
        if feed.dropped != self._samples_dropped:  # cannot happen while this thread drains every cycle
            log.error("the monitor's sample feed refused %d cycle(s)", feed.dropped - self._samples_dropped)
            self._samples_dropped = feed.dropped
        marker = ClockRead(at_ns=now_ns, samples=samples, samples_dropped=refused, index=self._reads)
        self._reads += 1
        rec.record(self._clock_topic, msgspec.json.encode(marker), now_ns, now_ns)

    def on_registry_load(self, now_ns: int, snap: RegistrySnapshot) -> None:
        self._snapshot = snap
        if self._recorder is None:
            return
        # Encoding a large fleet's snapshot takes long (144 ms, 2.6 MB at 10,000 vehicles): the
        # writer thread does it at its next poll; the snapshot is immutable and the record keeps now_ns.
        self._loads.append((now_ns, snap))

    # -- writer thread ------------------------------------------------------------------------

    def _poll_outputs(self) -> list[tuple[str, bytes, int, int]]:
        out: list[tuple[str, bytes, int, int]] = []
        while self._loads:
            at_ns, snap = self._loads.popleft()
            doc = RegistryLoad(now_ns=at_ns, snapshot=snapshot_to_doc(snap))
            out.append((self._registry_topic, msgspec.json.encode(doc), at_ns, at_ns))
        now = self._recorder.now_ns() if self._recorder is not None else time.time_ns()
        operator_of = self._operator_of
        if self._alerts is not None:
            for a in self._alerts.drain():
                op = operator_of(a.ownship_id) or _UNKNOWN_OPERATOR
                out.append(
                    (
                        keys.alert_key(self.airspace, op, a.ownship_id, a.obstacle_id),
                        encode(a, validate=False),
                        now,
                        a.eval_time_ns,
                    )
                )
        if self._links is not None:
            for r in self._links.drain():
                op = operator_of(r.vehicle_id) or _UNKNOWN_OPERATOR
                out.append(
                    (keys.link_key(self.airspace, op, r.vehicle_id), encode(r, validate=False), now, r.measured_at_ns)
                )
        if self._rejections is not None:
            for j in self._rejections.drain():
                out.append((self._rejection_topic, encode(j, validate=False), now, j.received_at_ns))
        return out

    def dropped(self) -> dict[str, int]:
        """Items the monitor's feeds to the recorder had to refuse, by feed."""
        feeds = {"samples": self._samples, "alerts": self._alerts, "rejections": self._rejections, "links": self._links}
        return {name: f.dropped for name, f in feeds.items() if f is not None}
