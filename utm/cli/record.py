"""``utm record``: record everything in an airspace from Zenoh into rotating MCAP files, until Ctrl-C.

The recorder is a Zenoh client of the routers (``--mode client --connect
tls/...`` with ``UTM_BUS_CREDENTIAL``; a peer or plain TCP only with
``--dev``, :func:`utm.transport.require_secure_bus`) that subscribes to
``utm/v2/<airspace>/**`` and to the tiled inputs ``utm/v3/<airspace>/**``.  SIGINT/SIGTERM finish the
current file cleanly (summary and footer); a ``kill -9`` loses at most the
flush interval, and ``utm audit recover`` repairs the cut file.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Annotated, Any

import typer

from utm.cli.metrics_option import DEFAULT_METRICS_HOST, MetricsHost, MetricsPort, serving_metrics
from utm.errors import DomainError

__all__ = ["app", "record"]

log = logging.getLogger(__name__)

app = typer.Typer(help="Record the airspace's Zenoh traffic into MCAP files.")


def _registry_snapshot(url: str) -> Any:
    from utm.audit.monitor_tap import snapshot_to_doc
    from utm.monitor.registry_source import SqlRegistry
    from utm.registry.db import create_engine_for, session_factory

    registry = SqlRegistry(session_factory(create_engine_for(url)))
    return lambda: snapshot_to_doc(registry.load(time.time_ns()))


@app.callback(invoke_without_command=True)
def record(
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the MCAP files.")] = Path("var/recordings"),
    airspace: Annotated[str | None, typer.Option(help="Airspace key chunk (default: UTM_AIRSPACE).")] = None,
    mode: Annotated[str | None, typer.Option(help="Zenoh mode, peer or client (default: UTM_ZENOH_MODE).")] = None,
    connect: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to connect to (repeatable).")] = None,
    listen: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to listen on (repeatable).")] = None,
    registry: Annotated[
        str | None, typer.Option(help="Registry database URL: its snapshot is written at each file start.")
    ] = None,
    flush_interval: Annotated[float, typer.Option(min=0.01, help="Seconds between chunk flushes + fsync.")] = 1.0,
    rotate_mb: Annotated[float, typer.Option(min=0.01, help="Rotate after this many MB.")] = 512.0,
    rotate_minutes: Annotated[float, typer.Option(min=0.001, help="Rotate after this many minutes.")] = 60.0,
    scene_hz: Annotated[float, typer.Option(min=0.0, help="Foxglove scene rate (0: off).")] = 10.0,
    queue_max: Annotated[int, typer.Option(min=1, help="Messages held in memory before dropping.")] = 1_000_000,
    run_for: Annotated[float | None, typer.Option("--for", min=0.0, help="Stop after this many seconds.")] = None,
    metrics_port: MetricsPort = None,
    metrics_host: MetricsHost = DEFAULT_METRICS_HOST,
    dev: Annotated[
        bool, typer.Option("--dev", help="Local development run: allow an unauthenticated bus (UTM_BUS_DEV=1).")
    ] = False,
) -> None:
    """Record until Ctrl-C (or ``--for`` seconds); print the files written and the drop count."""
    from prometheus_client import CollectorRegistry

    from utm.audit import Recorder, RecorderConfig
    from utm.audit.feed import ZenohFeed
    from utm.metrics import with_process_metrics
    from utm.settings import Settings
    from utm.transport import build_config, open_session, require_secure_bus, tls_from_settings
    from utm.wire.geodesy import EnuFrame

    settings = Settings()
    try:
        air = airspace or settings.airspace
        frame = EnuFrame(settings.airspace_lat0, settings.airspace_lon0, settings.airspace_alt0)
        cfg = RecorderConfig(
            out_dir=out,
            airspace=air,
            frame=frame,
            flush_interval_s=flush_interval,
            rotate_bytes=int(rotate_mb * 1e6),
            rotate_interval_s=rotate_minutes * 60.0,
            scene_rate_hz=scene_hz,
            queue_max=queue_max,
        )
        zmode = mode or settings.zenoh_mode
        if zmode not in ("peer", "client"):
            raise DomainError("mode", f"{zmode!r}: the recorder runs as a peer or a client")
        settings = settings.with_overrides(
            zenoh_mode=zmode, zenoh_connect=connect, zenoh_listen=listen, bus_dev=dev or None
        )
        require_secure_bus(settings, "utm record", ("recorder", "auditor", "service"))
        conf = build_config(
            mode=settings.zenoh_mode,
            connect=settings.zenoh_connect,
            listen=settings.zenoh_listen,
            tls=tls_from_settings(settings),
        )
        snapshot = _registry_snapshot(registry) if registry else None
    except DomainError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None

    stop = threading.Event()

    def on_signal(signum: int, frame_: FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    recorder = Recorder(cfg, snapshot=snapshot)
    metrics = CollectorRegistry()
    metrics.register(recorder.metrics_collector())
    try:
        with (  # the metrics port first: a refusal (exit 2) writes nothing
            serving_metrics(with_process_metrics(metrics), metrics_port, metrics_host),
            recorder,
            open_session(conf) as session,
            ZenohFeed(session, air, recorder) as feed,
        ):
            typer.echo(f"recording {', '.join(feed.key_exprs)} into {out}", err=True)
            stop.wait(run_for)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    stats = recorder.stats()
    for path in stats.files:
        typer.echo(str(path))
    typer.echo(f"written {stats.written}, dropped {stats.dropped}", err=True)
    if stats.failed:
        typer.echo(f"error: recording failed: {stats.failed}", err=True)
        raise typer.Exit(1)
