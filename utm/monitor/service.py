"""The monitor as a service: Zenoh in, engine, alerts and link reports out, registry in and out.

One worker thread runs :meth:`Monitor.step` every ``period_s``: drain the
state and batch subscriptions (their Zenoh callbacks only enqueue, see
:mod:`utm.transport.bus`), decode, ingest, evaluate at the injected clock's
time, publish alerts on ``utm/v2/<airspace>/alerts/<operator>/<ownship>/<obstacle>``
(``<operator>`` the ownship's) and, every ``link_publish_s``, link reports on
``.../links/<operator>/<vehicle>`` (both MONITORED, i.e. BLOCK congestion
control).  Certificates and
vehicles are reloaded every ``reload_s``; measured link statistics are
written to the registry every ``link_record_s``.

Tiles (opt-in, ``utm monitor --worker``): with a :class:`utm.monitor.workers.TileScope`
and a live-worker source the monitor subscribes to the ``utm/v3`` keys of the
regions it owns and their halo instead of the whole airspace, publishes only
the alerts and link reports of ownships in its regions (its id as the Zenoh
attachment of its alerts), re-announces the open conflicts of regions it takes
over, and clears those a departed worker left open that nobody found again
(:mod:`utm.monitor.workers`, :class:`~utm.monitor.workers.OpenLedger`).

Restart (policy "persist and reconcile"): the set of open conflicts is
written to ``state_file`` whenever it changes.  A restarted monitor reloads
certificates, rebuilds its tracks from the next broadcasts and announces
every conflict it finds again as a fresh transition; each pair that was
open before the restart and is not re-detected within ``restart_grace_s``
gets an explicit ``clear`` saying so.  No open conflict disappears silently.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np
from prometheus_client import CollectorRegistry

from utm.monitor.convert import to_wire_alert, to_wire_link_report
from utm.monitor.decode import StampedBatch, decode_samples
from utm.monitor.engine import MonitorEngine
from utm.monitor.hooks import FanOut
from utm.monitor.metrics import MonitorCollector, cycle_histogram, exposition
from utm.monitor.outbox import Outbox
from utm.monitor.picture import PictureTap
from utm.monitor.registry_source import RegistryPort
from utm.monitor.restart import OpenConflictStore
from utm.transport import Bus, Received, SampleQueue, Subscription
from utm.wire import Alert, LinkReport, Rejection, WireDecodeError, decode_alert, encode, keys
from utm.wire.geodesy import EnuFrame

if TYPE_CHECKING:
    from utm.monitor.alerts import AlertEvent
    from utm.monitor.linkcheck import LinkReportRecord
    from utm.monitor.workers import OpenLedger, TileScope

__all__ = ["LiveSource", "Monitor", "ServiceConfig"]


class LiveSource(Protocol):
    """The live monitor workers (:class:`utm.monitor.workers.LiveWorkers`)."""

    def snapshot(self) -> tuple[frozenset[str], int]: ...


logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ServiceConfig:
    """Timing and wiring of one monitor process (periods in s)."""

    airspace: str
    frame: EnuFrame
    period_s: float = 0.1
    reload_s: float = 5.0
    link_check_s: float = 1.0
    link_publish_s: float = 5.0
    link_record_s: float = 30.0
    history: int = 100_000
    max_payload_bytes: int = 64 * 1024 * 1024
    subscription_capacity: int = 65_536
    source: str = "monitor"
    state_file: Path | None = None
    restart_grace_s: float = 10.0
    max_publishers: int = 4096
    """Declared Zenoh publishers kept (alert and link keys); the least recently used beyond are closed."""
    links_per_publish: int = 250
    """Link reports put on Zenoh per ``link_publish_s`` round (round robin over broadcasters)."""
    alert_cache: int = 4
    """Last alerts each alert key's publisher keeps for subscribers that (re)join (Zenoh's advanced publisher,
    ``docs/deployment.md``); 0: plain publishers, an alert put while a subscriber reconnects is lost to it."""


class _Lap:
    """Adds the worker thread's CPU time since the previous lap to ``counter[stage]``."""

    def __init__(self, counter: dict[str, float]) -> None:
        self.counter = counter
        self.t = time.thread_time()

    def __call__(self, stage: str) -> None:
        t = time.thread_time()
        self.counter[stage] = self.counter.get(stage, 0.0) + (t - self.t)
        self.t = t


class Monitor:
    """Runs a :class:`MonitorEngine` against a bus and a registry."""

    def __init__(
        self,
        engine: MonitorEngine,
        bus: Bus,
        registry: RegistryPort,
        config: ServiceConfig,
        clock_ns: Callable[[], int] = time.time_ns,
        *,
        tiles: TileScope | None = None,
        live: LiveSource | None = None,
        interaction_distance_m: float | None = None,
        alert_buses: Sequence[Bus] = (),
        stall_s: float | None = None,
    ) -> None:
        self.engine = engine
        self.tiles = tiles
        self.live = live
        self.interaction_distance_m = interaction_distance_m
        self._tile_subs: dict[str, Subscription] = {}
        self._tile_queue = SampleQueue(config.subscription_capacity)
        """One hand-off for every region subscription; a worker's drops what is outside its regions and halo."""
        if tiles is not None:
            from utm.monitor.workers import ScopedQueue

            self._tile_queue = ScopedQueue(config.subscription_capacity, tiles.wants)
        self._live_seen = -1
        self._live_prev: frozenset[str] = frozenset()
        self._reannounce: set[str] = set()
        self._departed = False
        """A worker left: re-announce the open conflicts it published that this worker holds and owns."""
        self.stall_s = stall_s
        """Worker: an idle gap this long between the end of a cycle and the start of the next (its session
        lease: the process was stopped, or starved of every core) means the others took it for dead and
        their ledgers will clear its conflicts: it re-announces the open conflicts it owns.  A slow cycle
        is no such gap (Zenoh's own threads keep the session alive meanwhile)."""
        self._cycle_end_ns: int | None = None
        self._stalled_s = 0.0
        self._ledger: OpenLedger | None = None
        self._alert_sub: Subscription | None = None
        self._required_m = 0.0
        self.takeovers: deque[dict[str, float]] = deque(maxlen=100)
        """Per change of the live set: when it was seen and applied (ns), regions gained and lost."""
        self.bus = bus
        self.registry = registry
        self.config = config
        self.clock_ns = clock_ns
        self.alerts: FanOut[Alert] = FanOut("alerts")
        self.samples: FanOut[StampedBatch] = FanOut("samples")  # one item per cycle, for the recorder
        self.rejections: FanOut[Rejection] = FanOut("rejections")
        self.link_reports: FanOut[LinkReport] = FanOut("link_reports")
        self.picture = PictureTap(min_interval_s=config.period_s)  # read-only traffic picture for displays
        self.history: deque[tuple[int, Alert]] = deque(maxlen=config.history)
        self._next_index = 0
        self._history_lock = threading.Lock()
        self._subs: list[Subscription] = []
        self.outbox = Outbox(
            bus,
            max_publishers=config.max_publishers,
            attachment=None if tiles is None else tiles.worker_id.encode(),
            extra=alert_buses,
        )
        """Every Zenoh put (alerts with the worker's id as attachment, link reports), on ``bus`` and the
        ``alert_buses`` (more sessions to spread the publishers over); its own thread with ours."""
        self._link_cursor = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._due = {"reload": 0, "check": 0, "publish": 0, "record": 0}
        self.counters: Counter[str] = Counter()
        self.metrics = CollectorRegistry()
        """This monitor's Prometheus registry (its ``/metrics``); the recorder in ``utm serve`` joins it."""
        self.metrics.register(MonitorCollector(self))
        self.cycle_seconds = cycle_histogram(self.metrics)
        self.stage_cpu: dict[str, float] = {}
        """CPU seconds of the worker thread per stage (decode, ingest, evaluate, links, publish)."""
        self.last_cycle: dict[str, float] = {}
        self.open_store = OpenConflictStore(config.state_file, config.restart_grace_s)

    # -- lifecycle --------------------------------------------------------------------------

    def start(self, *, thread: bool = True) -> None:
        """Subscribe, load the registry, restore restart state, and (by default) start the worker thread."""
        air = self.config.airspace
        cap = self.config.subscription_capacity
        if self.tiles is None:
            self._subs = [
                self.bus.subscribe(keys.states_all(air), capacity=cap),
                self.bus.subscribe(keys.batches_all(air), capacity=cap),
            ]
        else:
            from utm.monitor.workers import OpenLedger

            self._ledger = OpenLedger(self.config.restart_grace_s)
            self._alert_sub = self.bus.subscribe(keys.alerts_all(air), capacity=cap)
            self._apply_live(force=True)
        now = self.clock_ns()
        self._reload(now)
        self.open_store.restore(now)
        if thread:
            self.outbox.start()
            self._thread = threading.Thread(target=self._run, name="utm-monitor", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the worker, undeclare subscriptions and publishers."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=60)
            self._thread = None
        for sub in [*self._subs, *self._tile_subs.values(), *([self._alert_sub] if self._alert_sub else [])]:
            sub.close()
        self._subs = []
        self._alert_sub = None
        self._tile_subs = {}
        self.outbox.close()

    def __enter__(self) -> Monitor:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        period = self.config.period_s
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                self.step()
            except Exception:  # the monitor must keep deciding; the failure is logged and counted
                self.counters["cycle_errors"] += 1
                logger.exception("monitor cycle failed")
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))

    # -- one cycle ----------------------------------------------------------------------------

    def step(self) -> list[Alert]:
        """Drain, ingest, evaluate, publish: one cycle.  Returns the alerts it published."""
        t0 = time.perf_counter()
        lap = _Lap(self.stage_cpu)
        cfg, eng = self.config, self.engine
        if self.tiles is not None:
            self._apply_live()
            self._hear_alerts()
            self._check_stall()
        received: list[Received] = []
        for sub in self._subs:
            received.extend(sub.drain())
        if self.tiles is not None:
            received.extend(self._tile_queue.drain())
        decoded = decode_samples(received, cfg.frame, max_bytes=cfg.max_payload_bytes, accuracy=eng.watches_accuracy)
        if received:
            self.samples.publish([StampedBatch(received, decoded.sample_send_ns)])
        lap("decode")
        for r in decoded.rejections:
            eng.count_rejection(r.kind, r.vehicle_id, r.seq, r.recv_ns, r.detail, r.key, r.payload_size)
        eng.ingest(decoded.observations)
        lap("ingest")
        now = self.clock_ns()
        if now >= self._due["reload"]:
            self._reload(now)
        result = eng.evaluate(now)
        lap("evaluate")
        events = list(result.alerts)
        if self.tiles is not None:
            self._check_interaction(result.query_radius_m)
            events = self._owned_events(events, now)
        if now >= self._due["check"]:
            self._due["check"] = now + int(cfg.link_check_s * 1e9)
            check = eng.check_links(now)
            events += check.alerts if self.tiles is None else self._owned_events(check.alerts, now)
            if now >= self._due["publish"]:
                self._due["publish"] = now + int(cfg.link_publish_s * 1e9)
                self._publish_links([to_wire_link_report(r) for r in self._owned_reports(check.reports)])
            if now >= self._due["record"]:
                self._due["record"] = now + int(cfg.link_record_s * 1e9)
                try:
                    reports = self._owned_reports(check.reports)
                    self.counters["links_recorded"] += self.registry.record_links(reports, cfg.source)
                except Exception:
                    self.counters["registry_errors"] += 1
                    logger.exception("writing measured links to the registry failed")
        lap("links")
        alerts = [to_wire_alert(a) for a in events]
        if self._ledger is not None and self.tiles is not None:
            alerts += self._ledger.orphans(self.tiles.worker_id, self.tiles.live, now)
        if self.open_store.path is not None:
            alerts += self.open_store.reconcile(eng.open_conflicts(), now)
        self._publish_alerts(alerts)
        self._forward_rejections()
        if alerts and self.open_store.path is not None:
            self.open_store.save(eng.open_conflicts())
        self.picture.offer(eng, now)
        lap("publish")
        dt_s = time.perf_counter() - t0
        self.cycle_seconds.observe(dt_s)
        self.last_cycle = {
            "tracks": result.tracks,
            "active": result.active,
            "candidates": result.candidates,
            "directed_pairs": result.directed_pairs,
            "received": len(received),
            "seconds": dt_s,
        }
        if self.tiles is not None:
            self.last_cycle["required_distance_m"] = self._required_m
            self._cycle_end_ns = self.clock_ns()
        return alerts

    # -- tiles (monitor workers) ------------------------------------------------------------

    def _apply_live(self, *, force: bool = False) -> None:
        """Follow the live set: new assignment, subscriptions diffed, gained regions queued for re-announcement."""
        assert self.tiles is not None
        seen_ns = time.time_ns()
        if self.live is None:
            live, changes = frozenset({self.tiles.worker_id}), 0
        else:
            live, changes = self.live.snapshot()
        if not force and changes == self._live_seen:
            return
        self._live_seen = changes
        gained, lost = self.tiles.update(live)
        departed = self._live_prev - self.tiles.live
        self._live_prev = self.tiles.live
        if departed and self._ledger is not None:
            now = self.clock_ns()
            for w in departed:
                self._ledger.left(w, now)
            self._departed = True
        wanted = self.tiles.key_exprs()
        cap = self.config.subscription_capacity
        for key in sorted(wanted - self._tile_subs.keys()):
            self._tile_subs[key] = self.bus.subscribe(key, capacity=cap, samples=self._tile_queue)
        for key in sorted(self._tile_subs.keys() - wanted):
            self._tile_subs.pop(key).close()
        if not force:
            self._reannounce |= gained
        self._reannounce -= lost
        self.counters["live_changes"] += 1
        self.takeovers.append(
            {
                "seen_ns": float(seen_ns),
                "applied_ns": float(time.time_ns()),
                "workers": float(len(live)),
                "gained": float(len(gained)),
                "lost": float(len(lost)),
                "owned": float(len(self.tiles.owned)),
                "subscriptions": float(len(self._tile_subs)),
            }
        )
        logger.info(
            "worker %s: %d live, owns %d region(s) (+%d -%d), %d halo tile(s), %d subscriptions",
            self.tiles.worker_id,
            len(live),
            len(self.tiles.owned),
            len(gained),
            len(lost),
            len(self.tiles.halo),
            len(self._tile_subs),
        )

    def _ownship_pos(self, vehicle_id: str) -> np.ndarray | None:
        row = self.engine.tracks.index_of(vehicle_id)
        if row is None or not self.engine.tracks.has_state[row]:
            return None
        return np.asarray(self.engine.tracks.pos[row])

    def _owned_events(self, events: list[AlertEvent], now: int) -> list[AlertEvent]:
        """The events whose ownship this worker's regions hold, plus re-announcements of regions just taken over."""
        assert self.tiles is not None
        out: list[AlertEvent] = []
        for e in events:
            pos = self._ownship_pos(e.ownship_id)
            if pos is not None and self.tiles.owns(pos):
                out.append(e)
            else:
                self.counters["alerts_not_owned"] += 1
        if self._reannounce or self._departed or self._stalled_s:
            gained, self._reannounce = self._reannounce, set()
            departed, self._departed = self._departed, False
            stalled, self._stalled_s = self._stalled_s, 0.0
            ledger, live = self._ledger, self.tiles.live
            pending = {(e.ownship_id, e.obstacle_id) for e in out}
            for e in self.engine.open_conflicts():
                pos = self._ownship_pos(e.ownship_id)
                pair = (e.ownship_id, e.obstacle_id)
                if pos is None or pair in pending or not self.tiles.owns(pos):
                    continue
                left = ledger.departed_publisher(pair, live) if (departed and ledger is not None) else None
                if stalled or left is not None or self.tiles.region_at(pos) in gained:
                    if stalled:
                        why = f"after a stall of {stalled:.1f} s"
                    else:
                        why = f"of worker {left}, which left" if left is not None else "of a region taken over"
                    out.append(replace(e, detail=f"re-announced by worker {self.tiles.worker_id} ({why}): {e.detail}"))
                    self.counters["reannounced"] += 1
        return out

    def _check_stall(self) -> None:
        """A cycle that starts ``stall_s`` or more after the previous one ended: re-announce at this cycle."""
        last = self._cycle_end_ns
        if self.stall_s is None or last is None:
            return
        gap = self.clock_ns() - last
        if gap >= self.stall_s * 1e9:
            self._stalled_s = gap / 1e9
            self.counters["stalls"] += 1
            logger.warning("worker: %.1f s since the previous cycle; re-announcing its open conflicts", self._stalled_s)

    def _hear_alerts(self) -> None:
        """Every alert of the airspace (every worker's, this one's too) into the ledger of open conflicts."""
        if self._alert_sub is None or self._ledger is None:
            return
        for r in self._alert_sub.drain():
            try:
                alert = decode_alert(r.payload)
            except WireDecodeError:
                self.counters["ledger_undecodable"] += 1
                continue
            worker = None if r.attachment is None else r.attachment.decode(errors="replace")
            self._ledger.observe(alert, r.key, worker, r.received_at_ns)

    def _owned_reports(self, reports: list[LinkReportRecord]) -> list[LinkReportRecord]:
        if self.tiles is None or not reports:
            return reports
        tracks = self.engine.tracks
        keep: list[int] = []
        rows: list[int] = []
        for i, r in enumerate(reports):
            row = tracks.index_of(r.vehicle_id)
            if row is not None and tracks.has_state[row]:
                keep.append(i)
                rows.append(row)
        if not keep:
            return []
        mask = self.tiles.owns_many(tracks.pos[np.asarray(rows, dtype=np.intp)])
        return [reports[i] for i, m in zip(keep, mask.tolist(), strict=True) if m]

    def _check_interaction(self, query_radius_m: float) -> None:
        """Count (and log, at most once a minute) a cycle whose search needed more than the interaction distance."""
        from utm.monitor.tiles import required_distance

        d = self.interaction_distance_m
        if d is None:
            return
        eng = self.engine
        n = len(eng.tracks)
        if n == 0:
            return
        speed = float(np.sqrt((eng.tracks.vel[:n] ** 2).sum(axis=1)).max(initial=0.0))
        p = eng.params
        uav = p.is_uav[:n] & p.complete[:n]
        inv_l = float((1.0 / p.values["l"][:n][uav]).max(initial=0.0)) if uav.any() else 0.0
        need = required_distance(query_radius_m, speed, inv_l, self.config.period_s)
        self._required_m = need
        if need > d:
            self.counters["interaction_exceeded"] += 1
            t = time.monotonic()
            if t - self._due.get("warned", 0) >= 60:
                self._due["warned"] = int(t)
                logger.warning(
                    "worker %s: this cycle needed pairs up to %.0f m apart, beyond the interaction distance %.0f m: "
                    "pairs across a region border farther apart than that may be missed (docs/monitor.md)",
                    self.tiles.worker_id if self.tiles else "",
                    need,
                    d,
                )

    def _reload(self, now: int) -> None:
        self._due["reload"] = now + int(self.config.reload_s * 1e9)
        try:
            snap = self.registry.load(now)
        except Exception:
            self.counters["registry_errors"] += 1
            logger.exception("reloading the registry failed; keeping the previous snapshot")
            return
        self.counters["registry_loads"] += 1
        if snap == self.engine.snapshot:
            return  # unchanged: keep the compiled tables
        self.engine.load_snapshot(snap)

    def _publish_alerts(self, alerts: list[Alert]) -> None:
        if not alerts:
            return
        air = self.config.airspace
        with self._history_lock:
            for a in alerts:
                self.history.append((self._next_index, a))
                self._next_index += 1
        operator_of = self.engine.operator_of
        ledger = self._ledger
        for a in alerts:
            op = operator_of(a.ownship_id)
            # a departed worker's conflict this one never held: the key it was heard on
            key = keys.alert_key(air, op, a.ownship_id, a.obstacle_id) if op is not None else None
            if key is None and ledger is not None:
                key = ledger.key_of((a.ownship_id, a.obstacle_id))
            if key is None:  # cannot happen for a tracked ownship; counted rather than sent on a made-up key
                self.counters["alerts_unrouted"] += 1
            else:
                self.outbox.alert(key, encode(a, validate=False), a.kind, self.config.alert_cache)
                if ledger is not None and self.tiles is not None:  # at once, not only when it comes back
                    ledger.observe(a, key, self.tiles.worker_id, self.clock_ns())
            self.counters[f"alert:{a.kind}"] += 1
        self.alerts.publish(alerts)

    def _publish_links(self, reports: list[LinkReport]) -> None:
        """Link reports go to the feeds in full; on Zenoh at most ``links_per_publish`` per round, round robin."""
        self.link_reports.publish(reports)
        if not reports:
            return
        air = self.config.airspace
        cap = min(len(reports), self.config.links_per_publish)
        start = self._link_cursor % len(reports)
        chosen = (reports[start:] + reports[:start])[:cap]
        self._link_cursor = start + cap
        operator_of = self.engine.operator_of
        for r in chosen:
            op = operator_of(r.vehicle_id)
            if op is not None:
                self.outbox.report(keys.link_key(air, op, r.vehicle_id), encode(r, validate=False))

    def _forward_rejections(self) -> None:
        rej = self.engine.drain_rejections()
        if not rej or not self.rejections.feeds:
            return
        air = self.config.airspace
        wire = [
            Rejection(
                key=r.key or (keys.state_key(air, r.operator, r.vehicle_id) if r.vehicle_id and r.operator else ""),
                reason_kind=r.kind,
                detail=(r.detail or f"{r.vehicle_id} seq {r.seq}")[:4096],
                received_at_ns=max(0, r.recv_ns),
                payload_size=r.payload_size,
            )
            for r in rej
        ]
        self.rejections.publish(wire)

    # -- history and open conflicts --------------------------------------------------------

    def alert_page(self, *, after: int = -1, limit: int = 100) -> tuple[list[tuple[int, Alert]], int]:
        """History entries with index > ``after`` (oldest first, at most ``limit``) and the next index."""
        with self._history_lock:
            items = [(i, a) for i, a in self.history if i > after][:limit]
            return items, self._next_index

    def open_conflicts(self) -> list[Alert]:
        return [to_wire_alert(a) for a in self.engine.open_conflicts()]

    # -- metrics ------------------------------------------------------------------------------

    def metrics_text(self) -> str:
        """Prometheus text (0.0.4) of :attr:`metrics`: rejections and alerts by kind, cycle time, tracks, drops."""
        return exposition(self.metrics)[0].decode()
