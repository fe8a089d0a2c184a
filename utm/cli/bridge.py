"""``utm bridge <source>``: real inputs onto the Zenoh key space (issue 14).

The set-up the commands share (bus options, stop event, publisher, metrics, link feed, summary) is in
:mod:`utm.cli.bridge_common`; each command here keeps only what its source needs.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from utm.cli.bridge_common import (
    Airspace,
    Connect,
    Dev,
    Fleet,
    LinkRegistry,
    Listen,
    Mode,
    Operator,
    Progress,
    Retime,
    RunFor,
    Speed,
    Tiled,
    WaitSubscribers,
    bus_config,
    echo_summary,
    publishing,
    stop_on_signals,
)
from utm.cli.metrics_option import MetricsHost, MetricsPort

if TYPE_CHECKING:
    from utm.bridge.msl import GeoidChoice

logger = logging.getLogger(__name__)

app = typer.Typer(
    help="Bridges: real sources (ADS-B, MAVLink, PX4 ULog, F3411 Remote ID) published as VehicleStates.",
    no_args_is_help=True,
)


@app.command("adsb")
def adsb(
    recording: Annotated[
        Path | None,
        typer.Option(
            exists=True,
            dir_okay=False,
            help="A recording: AVR / time-stamped AVR / CSV / jet1090 JSON lines / SBS lines, Beast binary, "
            "readsb trace_full JSON, OpenSky state vectors (REST JSON or traffic's records, .json[.gz]).",
        ),
    ] = None,
    source: Annotated[
        str | None,
        typer.Option("--source", help="Live receiver HOST:PORT (dump1090/readsb: AVR 30002, Beast 30005, SBS 30003)."),
    ] = None,
    input_format: Annotated[
        str,
        typer.Option(
            "--format",
            help="auto|lines|beast|sbs|readsb|opensky for a recording (auto sniffs); avr|beast|sbs for --source.",
        ),
    ] = "auto",
    operator: Operator = "adsb",
    airspace: Airspace = None,
    fleet: Fleet = None,
    tiled: Tiled = False,
    realtime: Annotated[bool, typer.Option("--realtime/--fast", help="Pace a recording by its time stamps.")] = False,
    retime: Annotated[
        bool,
        typer.Option("--retime", help="Shift the time stamps so the first message is now (replay as live)."),
    ] = False,
    from_s: Annotated[
        float, typer.Option("--from-s", min=0.0, help="Start this many s (of its time stamps) into a recording.")
    ] = 0.0,
    registry: Annotated[
        str | None,
        typer.Option(
            "--registry",
            help="Registry database URL: register every aircraft seen as a provisional crewed obstacle, and record "
            "the link statistics measured at the bridge (docs/uncertainty.md).",
        ),
    ] = None,
    connect: Connect = None,
    listen: Listen = None,
    mode: Mode = None,
    wait_subscribers: WaitSubscribers = 0.0,
    progress: Progress = True,
    metrics_port: MetricsPort = None,
    metrics_host: MetricsHost = "127.0.0.1",
    dev: Dev = False,
) -> None:
    """Decode ADS-B (pyModeS) from a recording or a live receiver port; print the summary with drops by reason."""
    from tqdm import tqdm

    from utm.bridge.adsb import AdsbBridge, RawFrame, StateVector
    from utm.bridge.adsb_sources import FORMATS, live_events, read_recording, tcp_chunks
    from utm.errors import DomainError

    if (recording is None) == (source is None):
        typer.echo("error: give exactly one of --recording and --source", err=True)
        raise typer.Exit(2)
    if source is not None and (realtime or retime or from_s > 0):
        typer.echo("error: --realtime, --retime and --from-s are for a --recording", err=True)
        raise typer.Exit(2)
    live_formats = ("auto", "avr", "beast", "sbs")
    if input_format not in (FORMATS if recording is not None else live_formats):
        allowed = FORMATS if recording is not None else live_formats
        typer.echo(f"error: --format {input_format!r}: one of {', '.join(allowed)}", err=True)
        raise typer.Exit(2)
    try:
        settings, conf = bus_config(
            "utm bridge adsb", ("operator", "service"), mode=mode, connect=connect, listen=listen, dev=dev
        )
        air = airspace or settings.airspace
    except DomainError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None

    registrar = None
    link_feed = None
    meter = None
    if registry is not None:
        from utm.bridge.linkstats import LinkMeter

        meter = LinkMeter()
    with stop_on_signals() as stop:
        try:
            with publishing(
                conf,
                "adsb",
                airspace=air,
                operator=operator,
                fleet=fleet,
                link_meter=meter,
                metrics_port=metrics_port,
                metrics_host=metrics_host,
                tiled=tiled,
                wait_subscribers=wait_subscribers,
            ) as pub:
                if registry is not None and meter is not None:
                    from utm.bridge.adsb_registry import CrewedRegistrar
                    from utm.bridge.linkstats_feed import LinkStatsFeed

                    registrar = CrewedRegistrar(registry, operator_id=operator, publisher=pub)
                    # ADS-B numbers nothing (no loss); delays only where the receiver stamped the frames
                    link_feed = LinkStatsFeed.open(registry, source=f"utm bridge adsb ({operator})", meter=meter)
                bridge = AdsbBridge(pub, retime=retime, on_published=registrar, live=source is not None)
                if recording is not None:
                    events = read_recording(recording, input_format, start=time.time())
                    bar = tqdm(events, unit="msg", disable=not progress or None, desc=recording.name)
                    first: tuple[float, float] | None = None  # (recording t, wall t) for --realtime
                    t_start: float | None = None  # the recording's first time stamp, for --from-s
                    for ev in bar:
                        if stop.is_set():
                            break
                        if from_s > 0 and isinstance(ev, RawFrame | StateVector) and ev.t is not None:
                            t_start = ev.t if t_start is None else t_start
                            if ev.t < t_start + from_s:
                                continue
                        if realtime and isinstance(ev, RawFrame | StateVector) and ev.t is not None:
                            if first is None:
                                first = (ev.t, time.monotonic())
                            delay = (ev.t - first[0]) - (time.monotonic() - first[1])
                            if delay > 0 and stop.wait(delay):
                                break
                        bridge.feed_event(ev)
                        if fleet is not None and pub.published % 64 == 0:
                            pub.flush()
                else:
                    assert source is not None
                    host, _, port = source.rpartition(":")
                    fmt = "avr" if input_format == "auto" else input_format

                    def flushed(chunks: Iterator[bytes]) -> Iterator[bytes]:
                        # a batch per received chunk (the source's tick): what a chunk gave is out
                        # before the bridge waits for more bytes
                        while True:
                            pub.flush()
                            chunk = next(chunks, None)
                            if chunk is None:
                                return
                            yield chunk

                    try:
                        chunks = tcp_chunks(host or "127.0.0.1", int(port), stop=stop.is_set)
                        for ev in live_events(fmt, flushed(chunks)):
                            bridge.feed_event(ev)
                    except (OSError, ValueError) as exc:
                        typer.echo(f"error: source {source}: {exc}", err=True)
                        raise typer.Exit(1) from None
            typer.echo(pub.summary().text(), err=True)
        finally:
            if link_feed is not None:
                link_feed.close()  # the last reports, after the registrar registered what it saw
            if registrar is not None:
                registrar.close()


def _vehicle_map(items: list[str]) -> dict[int, str]:
    from utm.errors import DomainError

    out: dict[int, str] = {}
    for item in items:
        sysid, sep, name = item.partition("=")
        if not sep or not sysid.isdigit():
            raise DomainError("vehicle", f"expected SYSID=VEHICLE_ID, got {item!r}")
        out[int(sysid)] = name
    return out


def _geoid_or_warn() -> GeoidChoice:
    """EGM96 for MSL-only altitudes; without the grid, say so now (those states are refused, the rest go out)."""
    from utm.bridge.msl import load_geoid_or_error

    geoid = load_geoid_or_error()
    if isinstance(geoid, Exception):
        typer.echo(f"warning: {geoid}", err=True)
    return geoid


@app.command("mavlink")
def mavlink(
    source: Annotated[
        str,
        typer.Argument(
            help="A .tlog file, udpin:HOST:PORT, tcp:HOST:PORT, or another pymavlink connection string (serial)."
        ),
    ],
    operator: Operator,
    airspace: Airspace = None,
    vehicle: Annotated[
        list[str] | None, typer.Option(help="SYSID=VEHICLE_ID (repeatable); default mav-<sysid>.")
    ] = None,
    fleet: Fleet = None,
    tiled: Tiled = False,
    speed: Speed = None,
    retime: Retime = False,
    run_for: RunFor = None,
    registry: LinkRegistry = None,
    connect: Connect = None,
    listen: Listen = None,
    mode: Mode = None,
    wait_subscribers: Annotated[
        float, typer.Option(min=0.0, help="Before a .tlog, wait up to this many s for a subscriber.")
    ] = 0.0,
    progress: Progress = True,
    metrics_port: MetricsPort = None,
    metrics_host: MetricsHost = "127.0.0.1",
    dev: Dev = False,
) -> None:
    """Bridge MAVLink GLOBAL_POSITION_INT/GPS_RAW_INT of every system to wire states; summary at the end."""
    from tqdm import tqdm

    from utm.bridge.linkstats import LinkMeter
    from utm.bridge.mavlink import open_source, run_bridge
    from utm.errors import DomainError

    try:
        if retime and speed != 1.0:
            raise DomainError("retime", "--retime needs --speed 1 (stamps must run at the wall clock's rate)")
        vehicle_ids = _vehicle_map(vehicle or [])
        settings, conf = bus_config(
            "utm bridge mavlink", ("operator",), mode=mode, connect=connect, listen=listen, dev=dev
        )
    except DomainError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None

    with stop_on_signals() as stop:
        geoid = _geoid_or_warn()
        try:
            conn = open_source(source)
        except (OSError, ValueError) as exc:  # a bad port, a refused TCP connection, a missing device
            typer.echo(f"error: cannot open {source}: {exc}", err=True)
            raise typer.Exit(2) from None
        timer = threading.Timer(run_for, stop.set) if (run_for is not None and conn.live) else None
        bar = tqdm(total=100.0, unit="%", disable=conn.live or not progress, leave=False)
        try:
            with publishing(
                conf,
                "mavlink",
                airspace=airspace or settings.airspace,
                operator=operator,
                fleet=fleet,
                link_meter=LinkMeter(),
                metrics_port=metrics_port,
                metrics_host=metrics_host,
                tiled=tiled,
                wait_subscribers=0.0 if conn.live else wait_subscribers,
                registry=registry,
            ) as pub:
                if timer is not None:
                    timer.start()
                typer.echo(f"bridging MAVLink from {source} as operator {operator}", err=True)

                def on_progress(percent: float) -> None:
                    bar.update(percent - bar.n)

                try:
                    run_bridge(
                        conn,
                        pub,
                        stop,
                        vehicle_ids=vehicle_ids,
                        geoid=geoid,
                        speed=speed,
                        retime=retime,
                        on_progress=on_progress,
                    )
                finally:
                    bar.close()
            echo_summary(pub)
        finally:
            if timer is not None:
                timer.cancel()
            conn.close()


@app.command("rid")
def rid(
    source: Annotated[
        str,
        typer.Argument(
            help="A recording (InterUSS flight record / injection JSON, or JSON Lines of /uss/flights responses), "
            "or a USS's F3411-22a flights URL (http(s)://.../uss/flights) to poll."
        ),
    ],
    operator: Operator,
    view: Annotated[
        str | None, typer.Option(help="Live: the area polled, lat1,lng1,lat2,lng2 (F3411: diagonal <= 7 km).")
    ] = None,
    interval: Annotated[float, typer.Option(min=0.05, help="Live: seconds between polls.")] = 1.0,
    token: Annotated[
        str | None, typer.Option(envvar="UTM_RID_TOKEN", help="Live: bearer token (scope rid.display_provider).")
    ] = None,
    record: Annotated[
        Path | None, typer.Option(dir_okay=False, help="Live: append every response as a JSON line to this file.")
    ] = None,
    speed: Speed = None,
    retime: Retime = False,
    registry: Annotated[
        str | None,
        typer.Option(
            "--registry",
            help="Registry database URL: record the links measured at the bridge (delay from the F3411 "
            "timestamp) for the registered vehicles (docs/uncertainty.md).",
        ),
    ] = None,
    run_for: RunFor = None,
    airspace: Airspace = None,
    fleet: Fleet = None,
    tiled: Tiled = False,
    connect: Connect = None,
    listen: Listen = None,
    mode: Mode = None,
    wait_subscribers: WaitSubscribers = 0.0,
    progress: Progress = True,
    metrics_port: MetricsPort = None,
    metrics_host: MetricsHost = "127.0.0.1",
    dev: Dev = False,
) -> None:
    """Bridge F3411 Remote ID (uas-standards' RIDAircraftState) to wire states; summary with drops at the end."""
    from tqdm import tqdm

    from utm.bridge.linkstats import LinkMeter
    from utm.bridge.rid import RidDecoder
    from utm.bridge.rid_source import RidItem, UssPoller, link_summary, policy_line, read_recording, run_bridge
    from utm.errors import DomainError

    live = source.startswith(("http://", "https://"))
    if live and view is None:
        typer.echo("error: a live source needs --view lat1,lng1,lat2,lng2", err=True)
        raise typer.Exit(2)
    if not live and not Path(source).is_file():
        typer.echo(f"error: {source} is neither a file nor an http(s) URL", err=True)
        raise typer.Exit(2)
    try:
        settings, conf = bus_config(
            "utm bridge rid", ("operator", "service"), mode=mode, connect=connect, listen=listen, dev=dev
        )
        air = airspace or settings.airspace
        poller = None
        if live:
            assert view is not None
            record_file = record.open("a", encoding="utf-8") if record is not None else None
            poller = UssPoller(source, view, token=token, interval_s=interval, record=record_file)
    except (DomainError, ValueError, OSError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None

    with stop_on_signals() as stop:
        timer = threading.Timer(run_for, stop.set) if (run_for is not None and live) else None
        bar = None
        meter = LinkMeter()
        link_feed = None
        try:
            with publishing(
                conf,
                "rid",
                airspace=air,
                operator=operator,
                fleet=fleet,
                link_meter=meter,
                metrics_port=metrics_port,
                metrics_host=metrics_host,
                tiled=tiled,
                wait_subscribers=wait_subscribers,
            ) as pub:
                typer.echo(f"bridging F3411 Remote ID from {source} as operator {operator}", err=True)
                typer.echo(policy_line(), err=True)
                if registry is not None:
                    from utm.bridge.linkstats_feed import LinkStatsFeed

                    link_feed = LinkStatsFeed.open(registry, source=f"utm bridge rid ({operator})", meter=meter)
                if poller is not None:
                    if timer is not None:
                        timer.start()
                    run_bridge(poller.items(stop), pub, stop)
                else:
                    items: Iterator[Any] = read_recording(Path(source))  # streamed: JSON Lines may be long
                    shift = 0
                    if retime:  # the first time stamp, without reading the rest
                        head: list[Any] = []
                        for it in items:
                            head.append(it)
                            if isinstance(it, RidItem) and it.t_s is not None:
                                shift = int((time.time() - it.t_s) * 1e9)
                                break
                        items = itertools.chain(head, items)
                    bar = tqdm(unit="state", disable=not progress or None, leave=False)
                    run_bridge(
                        items, pub, stop, decoder=RidDecoder(shift_ns=shift), speed=speed, on_item=lambda: bar.update()
                    )
            typer.echo(pub.summary().text(), err=True)
            typer.echo(link_summary(meter), err=True)
        finally:
            if link_feed is not None:
                link_feed.close()  # the last reports
                typer.echo(f"measured links recorded in the registry: {link_feed.links_written}", err=True)
            if bar is not None:
                bar.close()
            if timer is not None:
                timer.cancel()
            if poller is not None:
                poller.close()
                if poller.record is not None:
                    poller.record.close()


@app.command("ulog")
def ulog(
    path: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="A PX4 .ulg log file.")],
    operator: Operator,
    vehicle: Annotated[
        str | None, typer.Option(help="Vehicle id (default px4-<sys_uuid>, or px4-<file stem>).")
    ] = None,
    airspace: Airspace = None,
    fleet: Fleet = None,
    tiled: Tiled = False,
    speed: Speed = None,
    retime: Retime = False,
    registry: LinkRegistry = None,
    connect: Connect = None,
    listen: Listen = None,
    mode: Mode = None,
    wait_subscribers: WaitSubscribers = 0.0,
    progress: Progress = True,
    metrics_port: MetricsPort = None,
    metrics_host: MetricsHost = "127.0.0.1",
    dev: Dev = False,
) -> None:
    """Replay a PX4 ULog's position estimates (pyulog) as wire states; summary with drops by reason at the end."""
    from tqdm import tqdm

    from utm.bridge.linkstats import LinkMeter
    from utm.bridge.ulog import UlogFileError, decode_ulog, default_vehicle_id, load_ulog, run_bridge
    from utm.errors import DomainError
    from utm.wire import keys

    try:
        if retime and speed != 1.0:
            raise DomainError("retime", "--retime needs --speed 1 (stamps must run at the wall clock's rate)")
        settings, conf = bus_config(
            "utm bridge ulog", ("operator",), mode=mode, connect=connect, listen=listen, dev=dev
        )
        log = load_ulog(path)
        vehicle_id = keys.check_chunk("vehicle", vehicle or default_vehicle_id(log, path))
        decoded = decode_ulog(log, vehicle_id, _geoid_or_warn())
        if decoded.stream is None:
            raise DomainError("path", f"{path}: no vehicle_global_position or vehicle_gps_position in this log")
    except (DomainError, UlogFileError, OSError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None

    with stop_on_signals() as stop:
        bar = tqdm(total=100.0, unit="%", disable=not progress or None, leave=False, desc=path.name)
        with publishing(
            conf,
            "ulog",
            airspace=airspace or settings.airspace,
            operator=operator,
            fleet=fleet,
            link_meter=LinkMeter(),
            metrics_port=metrics_port,
            metrics_host=metrics_host,
            tiled=tiled,
            wait_subscribers=wait_subscribers,
            registry=registry,
        ) as pub:
            typer.echo(f"bridging {path.name} ({decoded.stream}) as {operator}/{vehicle_id}", err=True)

            def on_progress(percent: float) -> None:
                bar.update(percent - bar.n)

            try:
                run_bridge(decoded, pub, stop, speed=speed, retime=retime, on_progress=on_progress)
            finally:
                bar.close()
        echo_summary(pub)


@app.command("ros2")
def ros2(
    operator: Operator,
    vehicle: Annotated[str, typer.Option(help="Vehicle id of the drone (one bridge per drone).")],
    fix_topic: Annotated[
        str, typer.Option(help="sensor_msgs/msg/NavSatFix topic (altitude above the WGS84 ellipsoid).")
    ] = "/mavros/global_position/global",
    velocity_topic: Annotated[
        str, typer.Option(help="geometry_msgs/msg/TwistStamped topic, linear velocity in ENU (REP 103).")
    ] = "/mavros/global_position/raw/gps_vel",
    domain_id: Annotated[int, typer.Option(envvar="ROS_DOMAIN_ID", min=0, max=232, help="ROS 2 domain id.")] = 0,
    ros_connect: Annotated[
        list[str] | None, typer.Option(help="Zenoh endpoint of the ROS 2 network (rmw_zenohd; repeatable).")
    ] = None,
    run_for: Annotated[float | None, typer.Option("--for", min=0.0, help="Stop after this many s.")] = None,
    airspace: Airspace = None,
    fleet: Fleet = None,
    tiled: Tiled = False,
    registry: LinkRegistry = None,
    connect: Connect = None,
    listen: Listen = None,
    mode: Mode = None,
    metrics_port: MetricsPort = None,
    metrics_host: MetricsHost = "127.0.0.1",
    dev: Dev = False,
) -> None:
    """Bridge a ROS 2 drone's NavSatFix + TwistStamped over rmw_zenoh to wire states; summary at the end."""
    import json

    import zenoh

    from utm.bridge.linkstats import LinkMeter
    from utm.bridge.ros2 import run_bridge
    from utm.errors import DomainError
    from utm.wire import keys

    try:
        keys.check_chunk("vehicle", vehicle)
        settings, conf = bus_config(
            "utm bridge ros2", ("operator",), mode=mode, connect=connect, listen=listen, dev=dev
        )
        ros_conf = zenoh.Config()
        ros_conf.insert_json5("mode", '"peer"')
        ros_conf.insert_json5("scouting/multicast/enabled", "false")
        ros_conf.insert_json5("connect/endpoints", json.dumps(ros_connect or ["tcp/127.0.0.1:7447"]))
    except (DomainError, zenoh.ZError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None

    with stop_on_signals() as stop:
        timer = threading.Timer(run_for, stop.set) if run_for is not None else None
        try:
            with (
                zenoh.open(ros_conf) as ros_session,
                publishing(
                    conf,
                    "ros2",
                    airspace=airspace or settings.airspace,
                    operator=operator,
                    fleet=fleet,
                    link_meter=LinkMeter(),
                    metrics_port=metrics_port,
                    metrics_host=metrics_host,
                    tiled=tiled,
                    registry=registry,
                ) as pub,
            ):
                if timer is not None:
                    timer.start()
                typer.echo(f"bridging ROS 2 {fix_topic} + {velocity_topic} (domain {domain_id}) as {vehicle}", err=True)
                run_bridge(
                    ros_session,
                    pub,
                    stop,
                    vehicle_id=vehicle,
                    fix_topic=fix_topic,
                    velocity_topic=velocity_topic,
                    domain_id=domain_id,
                )
            echo_summary(pub)
        finally:
            if timer is not None:
                timer.cancel()
