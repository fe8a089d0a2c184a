"""``utm serve``: the embedded all-in-one service in one process, on one port.

Settings come from ``UTM_*`` environment variables (:class:`utm.settings.Settings`);
by default the registry is the SQLite file ``var/utm.sqlite3``, migrated on start.
In a deployment the service is a client of the Zenoh routers over mutual TLS
(``UTM_ZENOH_MODE=client``, ``UTM_ZENOH_CONNECT='["tls/<router>:7447"]'``,
``UTM_BUS_CREDENTIAL``, ``docs/bus.md``); anything else is refused unless
``--dev``/``UTM_BUS_DEV=1`` says it is a local development run.
What runs is :func:`utm.api.service.build_service_app`: the REST API and every
component that joins its lifespan (the monitor, the recorder).
"""

from __future__ import annotations

import gc
import logging
from typing import TYPE_CHECKING, Annotated

import typer

from utm.settings import Settings

if TYPE_CHECKING:
    import uvicorn

__all__ = ["app", "serve"]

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


app = typer.Typer(help="Run the embedded service (REST API and the parts that join it).")


@app.callback(invoke_without_command=True)
def serve(
    host: Annotated[str, typer.Option(help="Interface to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=0, max=65535, help="TCP port.")] = 8000,
    access_log: Annotated[bool, typer.Option(help="Log every request (costs throughput).")] = False,
    dev: Annotated[
        bool, typer.Option("--dev", help="Local development run: allow an unauthenticated bus (UTM_BUS_DEV=1).")
    ] = False,
) -> None:
    """Serve the API on HOST:PORT with one uvicorn worker until interrupted."""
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
