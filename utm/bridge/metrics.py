"""Prometheus metrics of a bridge (prometheus-client): what its :class:`StatePublisher` published and dropped.

Every ``utm bridge`` command takes ``--metrics-port PORT`` (and
``--metrics-host``, default ``127.0.0.1``) and then serves, on
``http://HOST:PORT/metrics``:

- ``utm_bridge_published_total{bridge}``: states put on the bus (or queued in a batch);
- ``utm_bridge_dropped_total{bridge,reason}``: inputs refused, by reason (``crc``,
  ``altitude_baro_only``, ``invalid_state``...; the publisher's own two reasons
  are always present, the bridge's from their first occurrence);
- ``utm_bridge_counted_total{bridge,what}``: what the bridge counted besides
  (``messages`` read, ``not_adsb``...);
- ``utm_bridge_puts_total{bridge}``: bus puts (one per state, or one per batch);
- ``utm_bridge_vehicles{bridge}``: vehicles seen;
- the process's ``process_*`` (CPU, memory, open files).

The numbers are the publisher's own counters, read when scraped
(:class:`BridgeCollector`), so the metrics and the summary printed at the end
cannot disagree and the bridge loop pays nothing per state for them.
Use::

    with StatePublisher(bus, airspace=air, operator_id=op) as pub, serve_bridge_metrics(pub, "adsb", port):
        ...
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator

from prometheus_client import CollectorRegistry
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector

from utm.bridge.publish import INVALID_ID, INVALID_STATE, StatePublisher
from utm.metrics import DEFAULT_METRICS_HOST, MetricsEndpoint, serve_metrics, with_process_metrics

__all__ = ["DEFAULT_METRICS_HOST", "BridgeCollector", "MetricsEndpoint", "bridge_registry", "serve_bridge_metrics"]


class BridgeCollector(Collector):
    """``utm_bridge_*`` of one publisher, labelled ``bridge`` (``adsb``, ``mavlink``...)."""

    def __init__(self, publisher: StatePublisher, bridge: str) -> None:
        self.publisher = publisher
        self.bridge = bridge

    def collect(self) -> Iterable[Metric]:
        s = self.publisher.summary()
        b = [self.bridge]
        published = CounterMetricFamily(
            "utm_bridge_published_total", "States put on the bus (or queued in a batch).", labels=["bridge"]
        )
        published.add_metric(b, s.published)
        dropped = CounterMetricFamily(
            "utm_bridge_dropped_total", "Inputs the bridge refused, by reason.", labels=["bridge", "reason"]
        )
        for reason, n in sorted({INVALID_ID: 0, INVALID_STATE: 0, **s.dropped}.items()):
            dropped.add_metric([*b, reason], n)
        counted = CounterMetricFamily(
            "utm_bridge_counted_total", "Other counts of the bridge (messages read...).", labels=["bridge", "what"]
        )
        for name, n in sorted(s.counters.items()):
            counted.add_metric([*b, name], n)
        puts = CounterMetricFamily("utm_bridge_puts_total", "Bus puts (one per state or batch).", labels=["bridge"])
        puts.add_metric(b, s.puts)
        vehicles = GaugeMetricFamily("utm_bridge_vehicles", "Vehicles seen so far.", labels=["bridge"])
        vehicles.add_metric(b, s.vehicles)
        return [published, dropped, counted, puts, vehicles]


def bridge_registry(publisher: StatePublisher, bridge: str) -> CollectorRegistry:
    """A registry of its own (never prometheus-client's global one) with the bridge's and the process's metrics."""
    registry = CollectorRegistry()
    registry.register(BridgeCollector(publisher, bridge))
    return with_process_metrics(registry)


@contextlib.contextmanager
def serve_bridge_metrics(
    publisher: StatePublisher, bridge: str, port: int | None, host: str = DEFAULT_METRICS_HOST
) -> Iterator[MetricsEndpoint | None]:
    """Serve the bridge's metrics on ``host:port`` (``0``: a free port) until the block ends; ``None``: no server.

    Raises ``OSError`` when the port cannot be bound (in use, no such address).
    """
    with serve_metrics(bridge_registry(publisher, bridge), port, host) as endpoint:
        yield endpoint
