"""The audit recorder's Prometheus metrics (prometheus-client), exported when scraped.

``utm serve`` registers :class:`RecorderCollector` in the monitor's registry,
so the service's one ``/metrics`` carries ``utm_audit_*`` beside ``utm_monitor_*``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

from prometheus_client import CollectorRegistry
from prometheus_client.core import Metric
from prometheus_client.exposition import generate_latest
from prometheus_client.registry import Collector

from utm.monitor.metrics import counter, gauge

if TYPE_CHECKING:
    from utm.audit.recorder import Recorder

__all__ = ["RecorderCollector", "recorder_metrics_text"]


class RecorderCollector(Collector):
    """``utm_audit_*``: written, dropped, queued, files, failed (names as before prometheus-client)."""

    def __init__(self, recorder: Recorder) -> None:
        self.recorder = recorder

    def collect(self) -> Iterable[Metric]:
        st = self.recorder.stats()
        return [
            counter("utm_audit_written_total", "Messages written to MCAP chunks.", st.written),
            counter("utm_audit_dropped_total", "Messages dropped because the queue was full or closed.", st.dropped),
            gauge("utm_audit_queued", "Messages waiting for the writer thread.", st.queued),
            counter("utm_audit_files_total", "MCAP files opened (rotation).", len(st.files)),
            gauge("utm_audit_failed", "1 if the writer thread stopped on an error.", int(st.failed is not None)),
        ]


def recorder_metrics_text(recorder: Recorder) -> str:
    """Prometheus text (0.0.4) of one recorder alone."""
    registry = CollectorRegistry()
    registry.register(RecorderCollector(recorder))
    return generate_latest(registry).decode()
