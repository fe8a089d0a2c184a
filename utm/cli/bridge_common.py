"""What every ``utm bridge <source>`` command shares: its bus options, the bus set-up, the stop event, the
publisher with its metrics and link feed, the subscriber probe and the summary.

A command takes the option aliases below (``operator: Operator``, ``connect: Connect = None``...), builds its
bus with :func:`bus_config` inside its own ``try`` (each command maps its own errors to exit 2), and runs
inside ``with stop_on_signals() as stop:`` and ``with publishing(...) as pub:``.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType
from typing import TYPE_CHECKING, Annotated

import typer

from utm.cli.metrics_option import serving_metrics

if TYPE_CHECKING:
    import zenoh

    from utm.bridge.linkstats import LinkMeter
    from utm.bridge.publish import StatePublisher
    from utm.settings import Settings

Operator = Annotated[str, typer.Option(help="Operator whose keys the states go out on.")]
Airspace = Annotated[str | None, typer.Option(help="Airspace key chunk (default UTM_AIRSPACE).")]
Fleet = Annotated[str | None, typer.Option(help="Publish StateBatches on this fleet's batch key.")]
Connect = Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to connect to (repeatable).")]
Listen = Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to listen on (repeatable).")]
Mode = Annotated[str | None, typer.Option(help="Zenoh mode: peer or client.")]
Dev = Annotated[
    bool, typer.Option("--dev", help="Local development run: allow an unauthenticated bus (UTM_BUS_DEV=1).")
]
WaitSubscribers = Annotated[
    float, typer.Option(min=0.0, help="Hold the first state until a subscriber listens on its key, up to this many s.")
]
Tiled = Annotated[
    bool,
    typer.Option(
        "--tiled",
        help="Publish on the tiled v3 keys, which monitor workers (utm monitor --worker) read, instead of v2.",
    ),
]
Progress = Annotated[bool, typer.Option(help="Progress bar for a recording (on a terminal).")]
Speed = Annotated[
    float | None,
    typer.Option(min=1e-6, help="Replay a recording at this many source s per wall s (default: as fast as it can)."),
]
Retime = Annotated[
    bool,
    typer.Option(
        "--retime", help="Shift a recording's time stamps so that its first state is sent now (needs --speed 1)."
    ),
]
RunFor = Annotated[float | None, typer.Option("--for", min=0.0, help="Stop a live source after this many s.")]
# --registry for the bridges whose registry use is the link feed alone (mavlink, ulog, ros2)
LinkRegistry = Annotated[
    str | None,
    typer.Option(
        "--registry",
        help="Registry database URL: record the link statistics measured at the bridge for registered vehicles.",
    ),
]


def bus_config(
    what: str,
    roles: tuple[str, ...],
    *,
    mode: str | None,
    connect: list[str] | None,
    listen: list[str] | None,
    dev: bool,
) -> tuple[Settings, zenoh.Config]:
    """The settings with the command's Zenoh options, and the session's config; a DomainError on an
    unauthenticated bus without ``--dev`` (the caller exits 2)."""
    from utm.settings import Settings
    from utm.transport import build_config, require_secure_bus, tls_from_settings

    settings = Settings().with_overrides(
        zenoh_mode=mode, zenoh_connect=connect, zenoh_listen=listen, bus_dev=dev or None
    )
    require_secure_bus(settings, what, roles)
    conf = build_config(
        mode=settings.zenoh_mode,
        connect=settings.zenoh_connect,
        listen=settings.zenoh_listen,
        tls=tls_from_settings(settings),
    )
    return settings, conf


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event that SIGINT and SIGTERM set while the block runs (a bridge stops cleanly and prints its
    summary); the previous handlers are back afterwards."""
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextlib.contextmanager
def bridge_metrics(pub: StatePublisher, bridge: str, port: int | None, host: str) -> Iterator[None]:
    """Serve ``pub``'s metrics while the block runs (nothing without a port); exit 2 if the port cannot be bound."""
    from utm.bridge.metrics import bridge_registry

    with serving_metrics(bridge_registry(pub, bridge), port, host):
        yield


@contextlib.contextmanager
def publishing(
    conf: zenoh.Config,
    bridge: str,
    *,
    airspace: str,
    operator: str,
    fleet: str | None,
    link_meter: LinkMeter | None,
    metrics_port: int | None,
    metrics_host: str,
    registry: str | None = None,
    tiled: bool = False,
    wait_subscribers: float = 0.0,
) -> Iterator[StatePublisher]:
    """A Zenoh session and a publisher on it for the block, its metrics served (utm_bridge_*, docs/metrics.md);
    with ``registry``, its measured links written into the registry too (see :func:`link_feed`).  ``tiled``
    and ``wait_subscribers`` are :class:`~utm.bridge.publish.StatePublisher`'s."""
    from utm.bridge.publish import StatePublisher
    from utm.transport import ZenohBus, open_session

    with (
        open_session(conf) as session,
        StatePublisher(
            ZenohBus(session),
            airspace=airspace,
            operator_id=operator,
            fleet=fleet,
            link_meter=link_meter,
            tiled=tiled,
            wait_subscribers_s=wait_subscribers,
        ) as pub,
        bridge_metrics(pub, bridge, metrics_port, metrics_host),
        link_feed(registry, f"utm bridge {bridge} ({operator})", pub),
    ):
        yield pub


@contextlib.contextmanager
def link_feed(registry: str | None, source: str, pub: StatePublisher) -> Iterator[None]:
    """With ``--registry``, write the publisher's measured links into the registry while the block runs."""
    if registry is None or pub.link_meter is None:
        yield
        return
    from sqlalchemy.exc import ArgumentError, SQLAlchemyError

    from utm.bridge.linkstats_feed import LinkStatsFeed

    try:
        feed = LinkStatsFeed.open(registry, source=source, meter=pub.link_meter)
    except (ArgumentError, SQLAlchemyError, ValueError) as exc:
        typer.echo(f"error: registry {registry}: {exc}", err=True)
        raise typer.Exit(2) from None
    try:
        yield
    finally:
        feed.close()
        typer.echo(f"registry: {feed.links_written} measured links recorded ({feed.failures} failed writes)", err=True)


def link_lines(meter: LinkMeter, limit: int = 20) -> str:
    """The measured link of each vehicle (the last window): interval, loss and delay, each with its basis."""

    def ms(x: float | None) -> str:
        return "-" if x is None else f"{x * 1e3:.1f} ms"

    lines = []
    reports = meter.reports()
    for r in reports[:limit]:
        loss = "not measurable" if r.loss_rate is None else f"{100 * r.loss_rate:.1f} % ({r.loss_basis})"
        interval = "-" if r.interval_mean_s is None else f"{r.interval_mean_s:.3f} s"
        delay = f"p50 {ms(r.delay_p50_s)} p99 {ms(r.delay_p99_s)}" if r.source_timed else "not measurable"
        lines.append(f"link {r.vehicle_id}: interval {interval}, loss {loss}, delay {delay} ({r.delay_basis})")
    if len(reports) > limit:
        lines.append(f"... and {len(reports) - limit} more vehicles")
    return "\n".join(lines)


def echo_summary(pub: StatePublisher) -> None:
    """The publisher's summary (drops by reason) and its measured links, on stderr."""
    typer.echo(pub.summary().text(), err=True)
    if pub.link_meter is not None and (links := link_lines(pub.link_meter)):
        typer.echo(links, err=True)
