"""``utm monitor``: run the conflict monitor alone against a registry URL and Zenoh routers.

For deployments where the API and the monitor scale separately.  The
registry is the database at ``--registry-url`` (default ``UTM_DATABASE_URL``
or the embedded SQLite file); Zenoh endpoints and airspace come from
``UTM_*`` settings unless given here; thresholds from ``UTM_MONITOR_*``.
Runs until Ctrl-C / SIGTERM, or for ``--for`` seconds.

``--worker ID`` (opt-in) makes it one of several monitor workers: it reads the
tiled ``utm/v3`` state keys of the regions it owns (rendezvous hashing over
the workers alive on Zenoh, ``docs/monitor.md`` "Tiles and workers") and
publishes the alerts of the ownships there.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from dataclasses import replace
from types import FrameType
from typing import Annotated, Any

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
    worker: Annotated[
        str | None,
        typer.Option(help="Run as monitor worker ID over the tiled v3 keys (liveliness + rendezvous hashing)."),
    ] = None,
    max_held_age: Annotated[
        float, typer.Option(min=0.0, help="Worker: largest held age (s) the interaction distance covers.")
    ] = 5.0,
    interaction_distance: Annotated[
        float | None,
        typer.Option(min=0.0, help="Worker: interaction distance (m); default derived from the registry."),
    ] = None,
    lease: Annotated[
        float,
        typer.Option(
            min=0.05, help="Worker: Zenoh session lease (s): a worker hung this long is taken for dead (Zenoh: 10)."
        ),
    ] = 1.0,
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
    from utm.monitor.tiles import derive
    from utm.monitor.workers import LiveWorkers, TileScope, airspace_regions, with_lease
    from utm.registry.db import create_engine_for, session_factory
    from utm.settings import Settings
    from utm.transport import ZenohBus, config_from_settings, open_session, require_secure_bus
    from utm.wire.keys import check_chunk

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
        if worker is not None:
            check_chunk("worker_id", worker)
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

        def session_conf() -> Any:
            conf = config_from_settings(settings)
            return conf if worker is None else with_lease(conf, lease)

        with open_session(session_conf()) as session, contextlib.ExitStack() as alert_sessions:
            # more sessions only as a client of routers: a peer's sessions would each listen on its endpoints
            extra = msettings.alert_sessions - 1 if settings.zenoh_mode == "client" else 0
            alert_buses = [ZenohBus(alert_sessions.enter_context(open_session(session_conf()))) for _ in range(extra)]
            registry = SqlRegistry(session_factory(engine))
            service_config = msettings.service_config(settings)
            engine_config = msettings.engine_config()
            live: LiveWorkers | None = None
            scope: TileScope | None = None
            distance: float | None = None
            if worker is not None:
                # the open conflicts of a worker's regions are re-announced by their next owner, not reconciled
                # from a file: a restarted worker's regions may belong to another worker by then
                service_config = replace(service_config, state_file=None)
                derived = derive(
                    engine_config,
                    registry.load(time.time_ns()),
                    time.time_ns(),
                    max_held_age_s=max_held_age,
                    period_s=service_config.period_s,
                )
                distance = derived.distance_m if interaction_distance is None else interaction_distance
                regions = airspace_regions(service_config.frame, msettings.airspace_range_m)
                scope = TileScope(worker, settings.airspace, service_config.frame, regions, distance)
                typer.echo(
                    f"worker {worker}: interaction distance {distance:.0f} m "
                    f"({'given' if interaction_distance is not None else 'derived'}; derived terms "
                    + ", ".join(f"{k} {v:.3g}" for k, v in derived.as_dict().items())
                    + f"), halo {scope.halo_rings} ring(s) of tiles, {len(regions)} region(s) in the airspace",
                    err=True,
                )
                live = LiveWorkers(session, settings.airspace, worker)
            mon = Monitor(
                MonitorEngine(engine_config),
                ZenohBus(session),
                registry,
                service_config,
                tiles=scope,
                live=live,
                interaction_distance_m=distance,
                alert_buses=alert_buses,
                stall_s=lease if worker is not None else None,
            )
            mon.start()
            logger.info("monitor on airspace %r, registry %s", settings.airspace, settings.resolved_database_url())
            if scope is not None:
                typer.echo(
                    f"worker {worker}: owns {len(scope.owned)} region(s) of {len(scope.live)} worker(s)", err=True
                )
            deadline = None if run_for is None else time.monotonic() + run_for
            try:
                with serving_metrics(with_process_metrics(mon.metrics), metrics_port, metrics_host):
                    while not stop.wait(0.2):
                        if deadline is not None and time.monotonic() >= deadline:
                            break
            finally:
                mon.stop()
                if live is not None:
                    live.close()
                logger.info("monitor stopped after %d cycles", mon.engine.counters["cycles"])
    finally:
        engine.dispose()
