"""``utm serve``: the embedded all-in-one service in one process, on one port.

Settings come from ``UTM_*`` environment variables (:class:`utm.settings.Settings`);
by default the registry is the SQLite file ``var/utm.sqlite3``, migrated on start.
In a deployment the service is a client of the Zenoh routers over mutual TLS
(``UTM_ZENOH_MODE=client``, ``UTM_ZENOH_CONNECT='["tls/<router>:7447"]'``,
``UTM_BUS_CREDENTIAL``, ``docs/bus.md``); anything else is refused unless
``--dev``/``UTM_BUS_DEV=1`` says it is a local development run.
What runs is :func:`utm.api.service.build_service_app`: the REST API and every
component that joins its lifespan (the monitor, the recorder).

``--workers N`` (N > 1) runs N uvicorn worker processes behind the one port (uvicorn's own
supervisor: the port is bound once and shared, the kernel hands each connection to one worker,
a worker that dies is replaced).  What the workers must share is checked before any starts
(:func:`worker_problems`, docs/api.md "Several workers"): the registry is PostgreSQL, the rate
limit counters are in a shared store (or the limit is off), the monitor and the recorder run as
their own processes, and no worker listens on a fixed Zenoh endpoint.  The signing keyring and the
bootstrap admin key are made once, here, before the workers start.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
from collections.abc import AsyncIterator
from typing import TYPE_CHECKING, Annotated

import typer
from fastapi import FastAPI

from utm.api.app import Component
from utm.settings import Settings

if TYPE_CHECKING:
    import uvicorn

__all__ = ["app", "serve", "worker_app", "worker_problems"]

logger = logging.getLogger(__name__)


def _frozen_after_startup(server_class: type[uvicorn.Server]) -> type[uvicorn.Server]:
    """A uvicorn server that moves everything alive after startup out of the cyclic GC's reach.

    The service starts with a large heap (numpy, SQLAlchemy, pydantic, Zenoh); a full
    collection scanning it took 100-175 ms and was the whole p99 tail of ``/v1/radius``.
    After ``gc.freeze()`` full collections scan only what requests allocate (about 1 ms).
    Measured with bench/bench_api.py: p99 of ``/v1/radius`` from 100-170 ms to under 10 ms.
    """

    class Server(server_class):  # type: ignore[valid-type,misc]
        async def startup(self, sockets: list[object] | None = None) -> None:
            await super().startup(sockets=sockets)
            gc.collect()
            gc.freeze()
            # Young collections are cheap once the heap is frozen; fewer of them cut the tail further.
            gc.set_threshold(10_000, 10, 10)

    return Server


WORKER_STARTUP_S = 60
"""How long the supervisor waits for a worker to start (or to answer its health check) before replacing it (s)."""


def _freeze_heap_component() -> Component:
    """The worker's version of :func:`_frozen_after_startup`: the same GC settings, entered last in the lifespan."""
    from utm.api.app import Component

    @contextlib.asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        gc.collect()
        gc.freeze()
        gc.set_threshold(10_000, 10, 10)
        yield

    return Component(name="frozen heap", lifespan=lifespan)


def worker_app() -> FastAPI:
    """The app of one ``utm serve --workers N`` worker (a uvicorn factory, called in each worker process)."""
    from utm.api.service import build_service_app

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s[%(process)d]: %(message)s")
    return build_service_app(Settings(), extra=[_freeze_heap_component()])


def worker_problems(settings: Settings) -> list[str]:
    """Why ``settings`` cannot run as several workers (empty: they can); each reason says what to set."""
    from utm.audit.settings import AuditSettings
    from utm.monitor.settings import MonitorSettings

    problems = []
    if not settings.resolved_database_url().startswith("postgresql"):
        problems.append(
            "the registry must be PostgreSQL (UTM_DATABASE_URL=postgresql+psycopg://...): SQLite's writers in"
            " different processes refuse each other"
        )
    if settings.rate_limit != "off" and settings.rate_limit_storage.removeprefix("async+").startswith("memory"):
        problems.append(
            "the rate limit counters must be shared (UTM_RATE_LIMIT_STORAGE=redis://host:6379 or"
            " memcached://host:11211), or UTM_RATE_LIMIT=off: with memory:// each worker counts alone"
        )
    if MonitorSettings().enabled:
        problems.append("the monitor runs as its own process (`utm monitor`): set UTM_MONITOR_ENABLED=false")
    if AuditSettings().enabled:
        problems.append("the recorder runs as its own process (`utm record`): set UTM_AUDIT_ENABLED=false")
    if settings.zenoh_listen:
        problems.append("workers cannot all listen on UTM_ZENOH_LISTEN: leave it empty (or use client mode)")
    return problems


def _prepare_shared(settings: Settings) -> None:
    """What every worker would otherwise race to create: the signing keyring and the bootstrap admin key."""
    from utm.api.app import bootstrap_admin
    from utm.registry.db import create_engine_for, session_factory
    from utm.signing.deployment import open_signer

    open_signer(settings)
    if settings.bootstrap_admin_key is not None:
        engine = create_engine_for(settings.resolved_database_url())
        try:
            bootstrap_admin(session_factory(engine), settings.bootstrap_admin_key.get_secret_value())
        finally:
            engine.dispose()


app = typer.Typer(help="Run the embedded service (REST API and the parts that join it).")


@app.callback(invoke_without_command=True)
def serve(
    host: Annotated[str, typer.Option(help="Interface to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=0, max=65535, help="TCP port.")] = 8000,
    access_log: Annotated[bool, typer.Option(help="Log every request (costs throughput).")] = False,
    dev: Annotated[
        bool, typer.Option("--dev", help="Local development run: allow an unauthenticated bus (UTM_BUS_DEV=1).")
    ] = False,
    workers: Annotated[
        int,
        typer.Option(
            min=1, max=64, help="Worker processes behind the one port (the API only; PostgreSQL; docs/api.md)."
        ),
    ] = 1,
) -> None:
    """Serve the API on HOST:PORT until interrupted, in one process or in WORKERS worker processes."""
    # The web stack is imported when serving, not for every `utm` command.
    import uvicorn

    from utm.api.service import build_service_app
    from utm.errors import DomainError
    from utm.transport import require_secure_bus

    settings = Settings().with_overrides(bus_dev=dev or None)
    try:
        require_secure_bus(settings, "utm serve", ("service",))
    except DomainError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    logger.info("registry: %s", settings.resolved_database_url())
    if workers > 1:
        _serve_workers(settings, host=host, port=port, access_log=access_log, workers=workers, dev=dev)
        return
    config = uvicorn.Config(
        build_service_app(settings),
        host=host,
        port=port,
        workers=1,
        access_log=access_log,
        log_config=None,  # keep the logging the root command configured
        server_header=False,
    )
    try:
        _frozen_after_startup(uvicorn.Server)(config).run()
    except KeyboardInterrupt:
        # uvicorn shuts down gracefully, then re-raises the SIGINT it caught: a clean stop, exit 0.
        logger.info("stopped")


def _serve_workers(settings: Settings, *, host: str, port: int, access_log: bool, workers: int, dev: bool) -> None:
    import uvicorn

    problems = worker_problems(settings)
    if problems:
        typer.echo(f"error: utm serve --workers {workers}: " + "; ".join(problems), err=True)
        raise typer.Exit(2)
    if dev:
        os.environ["UTM_BUS_DEV"] = "1"  # the workers read their settings from the environment
    _prepare_shared(settings)
    logger.info("serving on %s:%d with %d workers", host, port, workers)
    uvicorn.run(
        "utm.cli.serve:worker_app",
        factory=True,
        host=host,
        port=port,
        workers=workers,
        access_log=access_log,
        log_config=None,
        server_header=False,
        # a worker imports numpy, SQLAlchemy, pydantic and Zenoh before it answers: seconds on a loaded machine
        timeout_worker_healthcheck=WORKER_STARTUP_S,
    )
