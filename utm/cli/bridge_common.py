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
    from utm.transport.bus import Bus

Operator = Annotated[str, typer.Option(help="Operator whose keys the states go out on.")]
Airspace = Annotated[str | None, typer.Option(help="Airspace key chunk (default UTM_AIRSPACE).")]
Fleet = Annotated[str | None, typer.Option(help="Publish StateBatches on this fleet's batch key.")]
Connect = Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to connect to (repeatable).")]
Listen = Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to listen on (repeatable).")]
Mode = Annotated[str | None, typer.Option(help="Zenoh mode: peer or client.")]
Dev = Annotated[
    bool, typer.Option("--dev", help="Local development run: allow an unauthenticated bus (UTM_BUS_DEV=1).")
]
WaitSubscribers = Annotated[float, typer.Option(min=0.0, help="Wait up to this many s for a subscriber.")]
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
) -> Iterator[StatePublisher]:
    """A Zenoh session and a publisher on it for the block, its metrics served (utm_bridge_*, docs/metrics.md);
    with ``registry``, its measured links written into the registry too (see :func:`link_feed`)."""
    from utm.bridge.publish import StatePublisher
    from utm.transport import ZenohBus, open_session

    with (
        open_session(conf) as session,
        StatePublisher(
            ZenohBus(session), airspace=airspace, operator_id=operator, fleet=fleet, link_meter=link_meter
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


def probe_subscribers(bus: Bus, key: str, timeout: float) -> None:
    """Hold a recording's first state until someone listens on ``key`` (up to ``timeout`` s)."""
    from utm.transport.bus import wait_for_subscribers

    probe = bus.publisher(key)
    try:
        wait_for_subscribers(probe, timeout)
    finally:
        probe.close()


def probe_key(pub: StatePublisher, vehicle_id: str) -> str:
    """The key a publisher's first state goes out on (its batch key with a fleet)."""
    from utm.wire import keys

    if pub.fleet is not None:
        return keys.batch_key(pub.airspace, pub.operator_id, pub.fleet)
    return keys.state_key(pub.airspace, pub.operator_id, vehicle_id)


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
