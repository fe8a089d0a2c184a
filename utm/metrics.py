"""Serving a prometheus-client registry over HTTP, for the processes that have no API of their own.

The bridges, ``utm monitor`` and ``utm record`` take ``--metrics-port`` and
serve ``http://HOST:PORT/metrics`` with :func:`serve_metrics` (``utm serve``
has its ``/metrics`` route on the API instead).  Each process scrapes its own
:class:`prometheus_client.CollectorRegistry`, never the library's global one.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # prometheus-client is imported when metrics are served, not with every CLI command
    from prometheus_client import CollectorRegistry

__all__ = ["DEFAULT_METRICS_HOST", "MetricsEndpoint", "serve_metrics", "with_process_metrics"]

logger = logging.getLogger(__name__)

DEFAULT_METRICS_HOST = "127.0.0.1"
"""Loopback by default: expose the metrics on purpose, not by accident."""


@dataclass(frozen=True)
class MetricsEndpoint:
    """Where the metrics are served (the port the OS chose when asked for 0)."""

    host: str
    port: int

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/metrics"


def with_process_metrics(registry: CollectorRegistry) -> CollectorRegistry:
    """``registry`` with the process's ``process_*`` (CPU, memory, open files) added; returns it."""
    from prometheus_client import ProcessCollector

    ProcessCollector(registry=registry)
    return registry


@contextlib.contextmanager
def serve_metrics(
    registry: CollectorRegistry, port: int | None, host: str = DEFAULT_METRICS_HOST
) -> Iterator[MetricsEndpoint | None]:
    """Serve ``registry`` on ``host:port`` (``0``: a free port) until the block ends; ``None`` port: no server.

    Raises ``OSError`` when the port cannot be bound (in use, no such address).
    """
    if port is None:
        yield None
        return
    from prometheus_client import start_http_server

    server, thread = start_http_server(port, addr=host, registry=registry)
    try:
        endpoint = MetricsEndpoint(host, int(server.server_port))
        logger.debug("metrics on %s", endpoint.url)
        yield endpoint
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)
