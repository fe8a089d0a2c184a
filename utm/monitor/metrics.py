"""The monitor's Prometheus metrics, with ``prometheus-client``.

Each :class:`~utm.monitor.service.Monitor` has its own
:class:`prometheus_client.CollectorRegistry` (never the library's global
one: several monitors live in one test process).  Counters that the monitor
and its engine already keep (rejections by kind, alerts by kind, ...) are
exported at scrape time by :class:`MonitorCollector`, prometheus-client's
documented way to expose counts kept elsewhere, so the monitor's cycle pays
nothing per increment; the cycle time is a real
:class:`prometheus_client.Histogram`.  Other parts of the process (the audit
recorder in ``utm serve``) register their collectors into the same registry,
so that one ``/metrics`` shows them all.

:func:`exposition` renders a registry as the scraper asked for (Prometheus
text 0.0.4 by default, OpenMetrics on ``Accept: application/openmetrics-text``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator, Mapping
from typing import TYPE_CHECKING

from prometheus_client import CollectorRegistry, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.exposition import choose_encoder
from prometheus_client.registry import Collector

from utm.monitor.ingest import REJECTION_KINDS

if TYPE_CHECKING:
    from utm.monitor.service import Monitor

__all__ = [
    "CYCLE_BUCKETS_S",
    "MonitorCollector",
    "counter",
    "cycle_histogram",
    "exposition",
    "gauge",
]

#: Upper bounds (s) of the cycle-time histogram's buckets (the hand-written exporter's, kept).
CYCLE_BUCKETS_S = (0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0)


def counter(name: str, help_text: str, value: float | Mapping[str, float], label: str = "kind") -> CounterMetricFamily:
    """A counter family: one value, or one per label value (``{label="..."}``)."""
    if not isinstance(value, Mapping):
        return CounterMetricFamily(name, help_text, value=float(value))
    fam = CounterMetricFamily(name, help_text, labels=[label])
    for lv, v in sorted(value.items()):
        fam.add_metric([lv], float(v))
    return fam


def gauge(name: str, help_text: str, value: float | Mapping[str, float], label: str = "kind") -> GaugeMetricFamily:
    """A gauge family: one value, or one per label value (``{label="..."}``)."""
    if not isinstance(value, Mapping):
        return GaugeMetricFamily(name, help_text, value=float(value))
    fam = GaugeMetricFamily(name, help_text, labels=[label])
    for lv, v in sorted(value.items()):
        fam.add_metric([lv], float(v))
    return fam


def cycle_histogram(registry: CollectorRegistry) -> Histogram:
    """``utm_monitor_cycle_seconds``: wall time of one evaluation cycle, in ``registry``."""
    return Histogram(
        "utm_monitor_cycle_seconds", "Wall time of one evaluation cycle.", buckets=CYCLE_BUCKETS_S, registry=registry
    )


class MonitorCollector(Collector):
    """Exports a monitor's own counters and last-cycle gauges when scraped (names as before prometheus-client)."""

    def __init__(self, monitor: Monitor) -> None:
        self.monitor = monitor

    def collect(self) -> Iterable[Metric]:
        return list(self._families())

    def _families(self) -> Iterator[Metric]:
        mon = self.monitor
        ec = dict(mon.engine.counters)  # one copy: the worker thread goes on counting
        own = dict(mon.counters)
        yield counter(
            "utm_monitor_rejections_total",
            "Inputs refused (or counted) by kind.",
            {k: ec.get(k, 0) for k in (*REJECTION_KINDS, "unknown_vehicle", "seq_reset")},
        )
        yield counter(
            "utm_monitor_alerts_total",
            "Alerts published by kind.",
            {k.split(":", 1)[1]: v for k, v in own.items() if k.startswith("alert:")},
        )
        yield counter("utm_monitor_accepted_total", "States accepted into tracks.", ec.get("accepted", 0))
        yield counter("utm_monitor_cycles_total", "Evaluation cycles run.", ec.get("cycles", 0))
        if mon.tiles is not None:  # a monitor worker (utm monitor --worker)
            yield gauge("utm_monitor_worker_regions", "Regions this worker owns.", len(mon.tiles.owned))
            yield gauge(
                "utm_monitor_worker_halo_tiles", "Tiles held around the owned regions (the halo).", len(mon.tiles.halo)
            )
            yield gauge(
                "utm_monitor_worker_subscriptions",
                "Input subscriptions: owned regions and regions holding halo tiles.",
                len(mon._tile_subs),
            )
            yield counter(
                "utm_monitor_worker_outside_total",
                "Samples of subscribed regions outside the owned regions and the halo, dropped before decoding.",
                getattr(mon._tile_queue, "outside", 0),
            )
            yield gauge("utm_monitor_workers_live", "Live monitor workers this worker sees.", len(mon.tiles.live))
            yield counter(
                "utm_monitor_interaction_exceeded_total",
                "Cycles whose search needed more than the interaction distance.",
                own.get("interaction_exceeded", 0),
            )
            yield counter(
                "utm_monitor_reannounced_total",
                "Open conflicts re-announced on taking regions over.",
                own.get("reannounced", 0),
            )
            yield gauge(
                "utm_monitor_worker_ledger_open",
                "Conflicts open on the bus, as this worker's ledger holds them.",
                len(mon._ledger) if mon._ledger is not None else 0,
            )
            yield counter(
                "utm_monitor_worker_stalls_total", "Idle gaps of a lease or more between cycles.", own.get("stalls", 0)
            )
        yield counter("utm_monitor_cycle_errors_total", "Cycles that raised.", own.get("cycle_errors", 0))
        yield gauge(
            "utm_monitor_outbox_pending", "Puts queued for the outbox's thread (new keys).", mon.outbox.pending()
        )
        yield counter(
            "utm_monitor_outbox_declared_total",
            "Publishers the outbox declared (alert and link keys).",
            mon.outbox.declared,
        )
        yield counter(
            "utm_monitor_outbox_declare_seconds_total",
            "Wall time spent declaring those publishers.",
            mon.outbox.declare_s,
        )
        yield counter("utm_monitor_outbox_errors_total", "Puts that raised.", mon.outbox.errors)
        yield counter(
            "utm_monitor_registry_errors_total", "Registry reads/writes that failed.", own.get("registry_errors", 0)
        )
        yield counter(
            "utm_monitor_subscriber_dropped_total",
            "Samples dropped by full subscriber queues.",
            sum(s.dropped for s in mon._subs) + mon._tile_queue.dropped,
        )
        yield counter(
            "utm_monitor_feed_dropped_total",
            "Items dropped by slow consumers' feeds.",
            {
                f"{fan.kind}:{f.name}": f.dropped
                for fan in (mon.alerts, mon.samples, mon.rejections, mon.link_reports)
                for f in fan.feeds
            },
        )
        yield counter(
            "utm_monitor_stage_cpu_seconds_total",
            "CPU seconds of the worker thread per cycle stage.",
            dict(mon.stage_cpu),
        )
        lc = dict(mon.last_cycle)
        yield gauge("utm_monitor_tracks", "Vehicles ever tracked.", lc.get("tracks", 0))
        yield gauge("utm_monitor_active_tracks", "Tracks evaluated in the last cycle.", lc.get("active", 0))
        yield gauge("utm_monitor_candidates", "Candidate pairs in the last cycle.", lc.get("candidates", 0))
        yield gauge(
            "utm_monitor_directed_pairs", "Directed pairs evaluated in the last cycle.", lc.get("directed_pairs", 0)
        )
        yield gauge(
            "utm_monitor_open_conflicts",
            "Open pair states by kind.",
            dict(Counter(a.kind for a in mon.engine.open_conflicts())),
        )


def exposition(registry: CollectorRegistry, accept: str | None = None) -> tuple[bytes, str]:
    """``(body, content type)`` of every metric in ``registry``, in the format ``accept`` asks for."""
    encoder, content_type = choose_encoder(accept or "")
    return encoder(registry), content_type
