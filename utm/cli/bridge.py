"""``utm bridge <source>``: real sources into wire states on the ``utm/v2`` key space (issue 14).

Each command reads a live source or a recording, publishes through
:class:`utm.bridge.publish.StatePublisher` and prints its summary (drops by
reason) at the end or on Ctrl-C.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import Annotated

import typer

from utm.errors import DomainError

app = typer.Typer(help="Bridges: real traffic (MAVLink, ...) in as wire states.", no_args_is_help=True)


def _vehicle_map(items: list[str]) -> dict[int, str]:
    out: dict[int, str] = {}
    for item in items:
        sysid, sep, name = item.partition("=")
        if not sep or not sysid.isdigit():
            raise DomainError("vehicle", f"expected SYSID=VEHICLE_ID, got {item!r}")
        out[int(sysid)] = name
    return out


@app.command("mavlink")
def mavlink(
    source: Annotated[
        str, typer.Argument(help="A .tlog file, or a pymavlink connection string (udpin:127.0.0.1:14550, tcp:...).")
    ],
    operator: Annotated[str, typer.Option(help="Operator whose keys the states go out on.")],
    airspace: Annotated[str | None, typer.Option(help="Airspace key chunk (default UTM_AIRSPACE).")] = None,
    vehicle: Annotated[
        list[str] | None, typer.Option(help="SYSID=VEHICLE_ID (repeatable); default mav-<sysid>.")
    ] = None,
    speed: Annotated[
        float | None, typer.Option(min=1e-6, help="Replay a .tlog at this many source s per wall s (default: fast).")
    ] = None,
    run_for: Annotated[
        float | None, typer.Option("--for", min=0.0, help="Stop a live source after this many s.")
    ] = None,
    connect: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to connect to (repeatable).")] = None,
    listen: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to listen on (repeatable).")] = None,
    mode: Annotated[str | None, typer.Option(help="Zenoh mode: peer or client.")] = None,
    progress: Annotated[bool, typer.Option(help="Progress bar for a recording.")] = True,
    dev: Annotated[
        bool, typer.Option("--dev", help="Local development run: allow an unauthenticated bus (UTM_BUS_DEV=1).")
    ] = False,
) -> None:
    """Bridge MAVLink GLOBAL_POSITION_INT/GPS_RAW_INT of every system to wire states; summary at the end."""
    from tqdm import tqdm

    from utm.bridge.mavlink import open_source, run_bridge
    from utm.bridge.publish import StatePublisher
    from utm.settings import Settings
    from utm.transport import ZenohBus, build_config, open_session, require_secure_bus, tls_from_settings

    try:
        vehicle_ids = _vehicle_map(vehicle or [])
        settings = Settings().with_overrides(
            zenoh_mode=mode, zenoh_connect=connect, zenoh_listen=listen, bus_dev=dev or None
        )
        require_secure_bus(settings, "utm bridge mavlink", ("operator",))
        conf = build_config(
            mode=settings.zenoh_mode,
            connect=settings.zenoh_connect,
            listen=settings.zenoh_listen,
            tls=tls_from_settings(settings),
        )
    except DomainError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        conn = open_source(source)
    except (OSError, ValueError) as exc:
        typer.echo(f"error: cannot open {source}: {exc}", err=True)
        raise typer.Exit(2) from None
    timer = threading.Timer(run_for, stop.set) if (run_for is not None and conn.live) else None
    bar = tqdm(total=100.0, unit="%", disable=conn.live or not progress, leave=False)
    try:
        with (
            open_session(conf) as session,
            StatePublisher(ZenohBus(session), airspace=airspace or settings.airspace, operator_id=operator) as pub,
        ):
            if timer is not None:
                timer.start()
            typer.echo(f"bridging MAVLink from {source} as operator {operator}", err=True)

            def on_progress(percent: float) -> None:
                bar.update(percent - bar.n)

            try:
                run_bridge(conn, pub, stop, vehicle_ids=vehicle_ids, speed=speed, on_progress=on_progress)
            finally:
                bar.close()
        typer.echo(pub.summary().text())
    finally:
        if timer is not None:
            timer.cancel()
        conn.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
