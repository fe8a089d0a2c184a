"""``utm monitor``: run the conflict monitor alone against a registry URL and Zenoh routers.

For deployments where the API and the monitor scale separately.  The
registry is the database at ``--registry-url`` (default ``UTM_DATABASE_URL``
or the embedded SQLite file); Zenoh endpoints and airspace come from
``UTM_*`` settings unless given here; thresholds from ``UTM_MONITOR_*``.
Runs until Ctrl-C / SIGTERM, or for ``--for`` seconds.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from types import FrameType
from typing import Annotated

import typer

from utm.cli.metrics_option import DEFAULT_METRICS_HOST, MetricsHost, MetricsPort, serving_metrics

__all__ = ["app", "monitor"]

logger = logging.getLogger(__name__)

app = typer.Typer(help="Run the conflict monitor alone (registry URL + Zenoh routers).")


@app.callback(invoke_without_command=True)
def monitor(
    registry_url: Annotated[str | None, typer.Option(help="SQLAlchemy URL of the registry.")] = None,
    connect: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to connect to (repeatable).")] = None,
    listen: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to listen on (repeatable).")] = None,
    mode: Annotated[str | None, typer.Option(help="Zenoh mode: peer or client.")] = None,
    airspace: Annotated[str | None, typer.Option(help="Airspace key chunk.")] = None,
    policy: Annotated[str | None, typer.Option(help="Radius policy: certificate or recompute.")] = None,
    period: Annotated[float | None, typer.Option(min=0.001, help="Evaluation period (s).")] = None,
    run_for: Annotated[float | None, typer.Option("--for", min=0.0, help="Stop after this many seconds.")] = None,
    metrics_port: MetricsPort = None,
    metrics_host: MetricsHost = DEFAULT_METRICS_HOST,
    dev: Annotated[
        bool, typer.Option("--dev", help="Local development run: allow an unauthenticated bus (UTM_BUS_DEV=1).")
    ] = False,
) -> None:
    """Subscribe to the airspace's state and batch keys and publish alerts until interrupted."""
    from pydantic import ValidationError

    from utm.errors import DomainError
    from utm.metrics import with_process_metrics
    from utm.monitor.engine import MonitorEngine
    from utm.monitor.registry_source import SqlRegistry
    from utm.monitor.service import Monitor
    from utm.monitor.settings import MonitorSettings
    from utm.registry.db import create_engine_for, session_factory
    from utm.settings import Settings
    from utm.transport import ZenohBus, open_session, require_secure_bus

    try:
        settings = Settings().with_overrides(
            database_url=registry_url,
            zenoh_connect=connect,
            zenoh_listen=listen,
            zenoh_mode=mode,
            airspace=airspace,
            bus_dev=dev or None,
        )
        require_secure_bus(settings, "utm monitor", ("service",))
        mupdate: dict[str, object] = {}
        if policy is not None:
            mupdate["policy"] = policy
        if period is not None:
            mupdate["period_s"] = period
        msettings = MonitorSettings.model_validate({**MonitorSettings().model_dump(), **mupdate})
    except (ValidationError, DomainError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    engine = create_engine_for(settings.resolved_database_url())
    try:
        with open_session(settings) as session:
            mon = Monitor(
                MonitorEngine(msettings.engine_config()),
                ZenohBus(session),
                SqlRegistry(session_factory(engine)),
                msettings.service_config(settings),
            )
            mon.start()
            logger.info("monitor on airspace %r, registry %s", settings.airspace, settings.resolved_database_url())
            deadline = None if run_for is None else time.monotonic() + run_for
            try:
                with serving_metrics(with_process_metrics(mon.metrics), metrics_port, metrics_host):
                    while not stop.wait(0.2):
                        if deadline is not None and time.monotonic() >= deadline:
                            break
            finally:
                mon.stop()
                logger.info("monitor stopped after %d cycles", mon.engine.counters["cycles"])
    finally:
        engine.dispose()
