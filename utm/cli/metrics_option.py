"""``--metrics-port`` / ``--metrics-host``: the commands without an API serve their Prometheus metrics.

A command takes ``metrics_port: MetricsPort = None`` and
``metrics_host: MetricsHost = DEFAULT_METRICS_HOST`` and runs its loop inside
``serving_metrics(registry, metrics_port, metrics_host)``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import TYPE_CHECKING, Annotated

import typer

from utm.metrics import DEFAULT_METRICS_HOST

if TYPE_CHECKING:
    from prometheus_client import CollectorRegistry

__all__ = ["DEFAULT_METRICS_HOST", "MetricsHost", "MetricsPort", "serving_metrics"]

MetricsPort = Annotated[
    int | None,
    typer.Option(
        "--metrics-port",
        min=0,
        max=65535,
        help="Serve Prometheus metrics on this port (http://HOST:PORT/metrics); 0 = a free one, printed.",
    ),
]
MetricsHost = Annotated[str, typer.Option("--metrics-host", help="Address the metrics are served on.")]


@contextlib.contextmanager
def serving_metrics(registry: CollectorRegistry, port: int | None, host: str) -> Iterator[None]:
    """Serve ``registry`` while the block runs (nothing without a port); exit 2 if the port cannot be bound."""
    from utm.metrics import serve_metrics

    with contextlib.ExitStack() as stack:
        try:
            endpoint = stack.enter_context(serve_metrics(registry, port, host))
        except OSError as exc:
            typer.echo(f"error: cannot serve metrics on {host}:{port}: {exc}", err=True)
            raise typer.Exit(2) from None
        if endpoint is not None:
            typer.echo(f"metrics on {endpoint.url}", err=True)
        yield
