"""``utm router``: run a Zenoh router for the airspace until Ctrl-C (or SIGTERM).

``--bus DIR`` (a deployment, ``docs/bus.md``): TLS on ``--listen``
(default ``tls/127.0.0.1:7447``), mutual TLS with the bus CA, and an
``access_control`` generated from the registry's credentials in force, deny
by default; the router reloads when they change (checked every
``--reload-s``).  ``--connect tls/<host>:<port>`` (repeatable) links it to
the other routers of a mesh (same bus directory; ``ops/README.md``).
``--credential DIR`` is the router's own credential (``utm bus issue --role
router --host <its host>``) instead of the bus's shared ``router/``; it must
be in force in the registry.  Clients connect with
``UTM_ZENOH_MODE=client UTM_ZENOH_CONNECT='["tls/<host>:7447"]' UTM_BUS_CREDENTIAL=<dir>``.

Without ``--bus`` (development only): with ``--config`` the router reads a
Zenoh JSON5 file (``ops/zenoh/router.json5``); without it, it listens on
``--listen`` (default ``tcp/127.0.0.1:7447``) with multicast scouting off.
``--listen`` also overrides the file's endpoints.

Either way the router checks every 2 s (``--reload-s``) that it hears itself
and every router it is linked to (:class:`utm.transport.probe.RoutingProbe`);
when it does not (a panic inside Zenoh, a mesh link that forwards nothing,
``docs/deployment.md``) it logs why and exits with status 3 at once, for its
supervisor (``Restart=always``, ``utm cluster``) to start it again.  So it
does half a second after any Rust panic inside Zenoh, which Rust writes to
standard error (``utm.transport.panics``): a panicked router may still route
states and lose alerts and tokens.  A secured router whose own credential is
revoked or expires stops with status 2, which is not restarted.  Zenoh's own
log (warnings and up, ``RUST_LOG`` to change) goes to standard output.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Annotated

import typer

from utm.errors import DomainError

if TYPE_CHECKING:
    from utm.transport.panics import PanicWatch

__all__ = ["app", "router"]

logger = logging.getLogger(__name__)

app = typer.Typer(help="Run a Zenoh router (ops/zenoh/router.json5).")


@app.callback(invoke_without_command=True)
def router(
    config: Annotated[Path | None, typer.Option(help="Zenoh JSON5 configuration file (not with --bus).")] = None,
    listen: Annotated[list[str] | None, typer.Option(help="Endpoint to listen on (repeatable).")] = None,
    run_for: Annotated[
        float | None, typer.Option("--for", min=0.0, help="Stop after this many seconds (default: until Ctrl-C).")
    ] = None,
    bus: Annotated[
        Path | None, typer.Option(help="Bus directory (utm bus init): TLS, mutual TLS and ACL from the registry.")
    ] = None,
    registry: Annotated[
        str | None, typer.Option(help="Registry URL (with --bus); default: UTM_DATABASE_URL or the SQLite file.")
    ] = None,
    reload_s: Annotated[
        float, typer.Option(min=0.05, help="How often the registry (with --bus) and the routing are checked.")
    ] = 2.0,
    reload_stagger_s: Annotated[
        float,
        typer.Option(
            min=0.0,
            help="With --bus: a changed ACL is loaded k times this late, k the router's place in the mesh "
            "(its own credential's), so one router of the mesh reloads at a time; 0: all at once.",
        ),
    ] = 5.0,
    status_file: Annotated[
        Path | None, typer.Option(help="Write the ACL generation here after every (re)load (with --bus).")
    ] = None,
    connect: Annotated[
        list[str] | None,
        typer.Option(help="Another router of the mesh to link to, tls/<host>:<port> (repeatable; with --bus)."),
    ] = None,
    credential: Annotated[
        Path | None,
        typer.Option(help="This router's own credential (utm bus issue --role router); default: the bus's router/."),
    ] = None,
) -> None:
    """Open a Zenoh session in router mode and keep it open until interrupted."""
    from utm.transport import build_config, load_config_file, open_session

    _zenoh_log()
    if bus is not None:
        if config is not None:
            typer.echo("error: --config and --bus exclude each other (--bus builds the whole configuration)", err=True)
            raise typer.Exit(2)
        where = listen or ["tls/127.0.0.1:7447"]
        _secured(bus, where, registry, reload_s, reload_stagger_s, status_file, run_for, connect or [], credential)
        return
    if connect or credential:
        typer.echo("error: --connect and --credential are for a secured router; they need --bus", err=True)
        raise typer.Exit(2)
    logger.warning("router without --bus: no TLS, no access control; anyone who reaches it can put any key")
    try:
        if config is None:
            conf = build_config(mode="router", listen=listen or ["tcp/127.0.0.1:7447"])
        else:
            conf = load_config_file(config)
            if listen:
                build_config(listen=listen)  # validates the endpoints
                conf.insert_json5("listen/endpoints", json.dumps(listen))
        mode = json.loads(conf.get_json("mode"))
        if mode != "router":
            raise DomainError("mode", f"{config} configures mode {mode!r}; `utm router` needs mode 'router'")
    except DomainError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None

    from utm.transport.probe import RoutingProbe

    _exit_on_panic()
    with _until_sigterm() as stop, open_session(conf) as session:
        endpoints = json.loads(conf.get_json("listen/endpoints"))
        logger.info("zenoh router %s listening on %s", session.zid(), ", ".join(endpoints))
        probe = RoutingProbe(session)
        deadline = None if run_for is None else time.monotonic() + run_for
        try:
            while not stop.wait(reload_s if deadline is None else max(0.0, min(reload_s, deadline - time.monotonic()))):
                if deadline is not None and time.monotonic() >= deadline:
                    break
                if (reason := probe.check()) is not None:
                    _exit_broken(f"router {session.zid()}: {reason}")
        except KeyboardInterrupt:
            pass
    logger.info("zenoh router stopped")


def _zenoh_log() -> None:
    """Zenoh's own log on standard output, warnings and up unless ``RUST_LOG`` says otherwise; no colours in a
    file."""
    import zenoh

    if not sys.stdout.isatty():
        os.environ.setdefault("NO_COLOR", "1")
    zenoh.init_log_from_env_or("warn")


def _exit_on_panic() -> None:
    """Exit with status 3 half a second after a Rust panic inside Zenoh (its backtrace goes to the log first):
    its state is suspect from then on, even where it still routes (``utm.transport.panics``)."""
    from utm.transport.panics import PanicWatch

    def on_panic(line: str) -> None:
        threading.Timer(0.5, _exit_broken, args=(f"Zenoh panicked: {line}",)).start()

    global _panic_watch
    _panic_watch = PanicWatch(on_panic)


_panic_watch: PanicWatch | None = None


def _exit_broken(reason: str) -> None:
    """Log why the router no longer routes and exit with status 3 now, without closing its Zenoh session (that
    may panic or hang in the broken runtime too)."""
    logger.error("the router no longer routes, exiting to be restarted: %s", reason)
    logging.shutdown()
    sys.stdout.flush()
    if _panic_watch is not None:
        _panic_watch.close()  # what is still in its pipe reaches the log (os._exit skips the exit handlers)
    sys.stderr.flush()
    os._exit(3)


@contextlib.contextmanager
def _until_sigterm() -> Iterator[threading.Event]:
    """An event that SIGTERM sets while the block runs (the previous handler comes back after it)."""
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = signal.signal(signal.SIGTERM, on_signal)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGTERM, previous)


def _secured(
    bus_dir: Path,
    listen: list[str],
    registry: str | None,
    reload_s: float,
    stagger_s: float,
    status: Path | None,
    run_for: float | None,
    connect: list[str],
    credential: Path | None,
) -> None:
    from sqlalchemy.exc import SQLAlchemyError

    from utm.bus.deployment import BusDir, load_credential
    from utm.bus.router import ReloadingRouter, RoutingBrokenError
    from utm.settings import Settings

    try:
        runner = ReloadingRouter(
            BusDir.open(bus_dir),
            listen,
            registry or Settings().resolved_database_url(),
            poll_s=reload_s,
            stagger_s=stagger_s,
            status_file=status,
            connect=connect,
            credential=None if credential is None else load_credential(credential),
        )
        runner.check_credential()
    except DomainError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    except SQLAlchemyError as exc:
        typer.echo(f"error: registry unreadable ({exc.__class__.__name__}); run `utm db upgrade`? {exc}", err=True)
        raise typer.Exit(2) from None
    _exit_on_panic()
    with _until_sigterm() as stop:
        try:
            logger.info(
                "secured zenoh router on %s (bus %s, checked every %.2f s, reloads staggered by %.1f s%s)",
                ", ".join(listen),
                bus_dir,
                reload_s,
                stagger_s,
                f", mesh with {', '.join(connect)}" if connect else "",
            )
            runner.run(stop, run_for=run_for)
        except KeyboardInterrupt:
            pass
        except RoutingBrokenError as exc:
            _exit_broken(str(exc))
        except DomainError as exc:  # its credential revoked or expired while it ran
            logger.error("%s; stopping", exc)
            raise typer.Exit(2) from None
        except SQLAlchemyError as exc:
            typer.echo(f"error: registry unreadable ({exc.__class__.__name__}); run `utm db upgrade`? {exc}", err=True)
            raise typer.Exit(2) from None
    logger.info("zenoh router stopped")
