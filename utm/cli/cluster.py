"""``utm cluster up``: a small cluster on this machine, each part its own process, until Ctrl-C (or SIGTERM).

A throw-away PostgreSQL (or ``--database URL``), migrated; the secured bus (a CA, one certificate per router);
``--routers M`` meshed routers; ``--workers N`` monitor workers; the API; optionally the recorder.  It prints
the endpoints (``--json``: as ``<dir>/cluster.json`` holds them), keeps running until interrupted, then stops
every part by its pid in the reverse order of start.  See ``docs/deployment.md`` ("A cluster on one machine").
"""

from __future__ import annotations

import json
import shutil
import signal
import tempfile
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer

__all__ = ["app"]

app = typer.Typer(help="A small cluster on this machine (routers, monitor workers, API, PostgreSQL).")


@app.callback()
def _group() -> None:
    """A small cluster on this machine, each part its own process."""


@app.command("up")
def up(
    workers: Annotated[int, typer.Option(min=0, help="Monitor workers (utm monitor --worker wK).")] = 2,
    routers: Annotated[int, typer.Option(min=1, help="Routers, meshed over mutual TLS.")] = 2,
    database: Annotated[
        str | None,
        typer.Option(help="An existing PostgreSQL (postgresql+psycopg://...); default: a throw-away server."),
    ] = None,
    directory: Annotated[
        Path | None,
        typer.Option("--dir", help="New or empty directory for bus, logs, keys (kept); default: a temporary one."),
    ] = None,
    keep: Annotated[bool, typer.Option(help="Keep the default temporary directory after the stop.")] = False,
    api_port: Annotated[int, typer.Option(min=0, max=65535, help="The API's port (0: a free one).")] = 0,
    api: Annotated[bool, typer.Option(help="Run the API (utm serve).")] = True,
    recorder: Annotated[bool, typer.Option(help="Run the recorder (utm record) into <dir>/recordings.")] = False,
    simulation: Annotated[bool, typer.Option(help="A simulation bus (simulator credentials, truth keys).")] = False,
    airspace: Annotated[str, typer.Option(help="Airspace key chunk.")] = "default",
    as_json: Annotated[bool, typer.Option("--json", help="Print the endpoints as one JSON document.")] = False,
    run_for: Annotated[
        float | None, typer.Option("--for", min=0.0, help="Stop after this many seconds (default: until Ctrl-C).")
    ] = None,
) -> None:
    """Start the cluster, print its endpoints, run until Ctrl-C / SIGTERM, then stop it in reverse order."""
    from utm.cluster import Cluster, ClusterSpec
    from utm.errors import DomainError, UtmError
    from utm.wire.keys import check_chunk

    try:
        check_chunk("airspace", airspace)
        spec = ClusterSpec(
            workers=workers,
            routers=routers,
            database_url=database,
            api=api,
            recorder=recorder,
            simulation=simulation,
            airspace=airspace,
            api_port=api_port,
        )
        spec.check()
        if directory is not None and directory.exists() and any(directory.iterdir()):
            raise DomainError("dir", f"{directory} is not empty: give a new or empty directory")
    except UtmError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    temporary = directory is None
    where = Path(tempfile.mkdtemp(prefix="utm-cluster-")) if directory is None else directory
    cluster = Cluster(spec, where)
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()
        if not cluster_ready.is_set():
            raise KeyboardInterrupt  # still starting: up() stops what it started

    cluster_ready = threading.Event()
    previous = signal.signal(signal.SIGTERM, on_signal)
    t0 = time.monotonic()
    code = 0
    try:
        try:
            cluster.up()
        except UtmError as exc:
            typer.echo(f"error: {exc}", err=True)
            code = 1
        else:
            cluster_ready.set()
            _print(cluster.describe(), time.monotonic() - t0, as_json)
            deadline = None if run_for is None else time.monotonic() + run_for
            while not stop.wait(0.5):
                if deadline is not None and time.monotonic() >= deadline:
                    break
                gone = cluster.exited()
                if gone:
                    typer.echo(
                        f"error: {', '.join(gone)} exited; stopping the cluster (logs: {cluster.logs})", err=True
                    )
                    code = 1
                    break
    except KeyboardInterrupt:
        pass
    finally:
        # A second Ctrl-C / SIGTERM must not leave half of the cluster running.
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        typer.echo("stopping the cluster", err=True)
        cluster.down()
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        if temporary and not keep:
            shutil.rmtree(where, ignore_errors=True)
        typer.echo("cluster stopped", err=True)
    raise typer.Exit(code)


def _print(about: dict[str, object], took_s: float, as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(about, indent=2))
        return
    lines = [f"utm cluster ready in {took_s:.1f} s; directory {about['directory']}"]
    lines.append(f"  registry   {about['database_url']} ({about['database']})")
    if about["api"]:
        lines.append(f"  api        {about['api']}  (admin key in {about['admin_key_file']})")
    routers = about["routers"]
    assert isinstance(routers, list)
    for r in routers:
        lines.append(f"  {r['name']:<10} {r['endpoint']}  pid {r['pid']}  certificate {r['common_name']}")
    workers = about["workers"]
    assert isinstance(workers, list)
    for w in workers:
        lines.append(f"  {'worker ' + w['id']:<10} pid {w['pid']}  metrics {w['metrics']}")
    recorder = about["recorder"]
    if isinstance(recorder, dict):
        lines.append(f"  recorder   pid {recorder['pid']}  into {recorder['out']}")
    lines.append(f"  service    credential {about['service_credential']}")
    lines.append(f"  logs       {about['logs']}")
    connect = json.dumps([r["endpoint"] for r in routers], separators=(",", ":"))
    lines.append(
        f"A client: UTM_ZENOH_MODE=client UTM_ZENOH_CONNECT='{connect}' UTM_BUS_CREDENTIAL=<dir from "
        f"utm bus issue {about['bus']} --registry {about['database_url']}>"
    )
    lines.append("Ctrl-C or SIGTERM stops it.")
    typer.echo("\n".join(lines))
