"""Root of the ``utm`` command: mounts the sub-command groups and configures logging."""

from __future__ import annotations

import logging
from typing import Annotated

import typer

from utm.cli import (
    audit,
    bridge,
    bus,
    certificates,
    db,
    keys,
    monitor,
    paper,
    record,
    router,
    run,
    schemas,
    serve,
    signing,
    sim,
)

app = typer.Typer(
    help="utm: certified safety radii for UAV pairs, a registry, an API and a live monitor.", no_args_is_help=True
)
app.add_typer(schemas.app, name="schemas")
app.add_typer(db.app, name="db")
app.add_typer(keys.app, name="keys")
app.add_typer(paper.app, name="paper")
app.add_typer(serve.app, name="serve")
app.add_typer(router.app, name="router")
app.add_typer(bus.app, name="bus")
app.add_typer(record.app, name="record")
app.add_typer(audit.app, name="audit")
app.add_typer(monitor.app, name="monitor")
app.add_typer(sim.app, name="sim")
app.add_typer(bridge.app, name="bridge")
app.add_typer(signing.app, name="signing")
app.add_typer(certificates.app, name="certificates")
app.command("run")(run.run)


@app.callback()
def _root(verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Debug logging.")] = False) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )


def main() -> None:
    app()
