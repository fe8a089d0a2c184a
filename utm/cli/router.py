"""``utm router``: run a Zenoh router for the airspace until Ctrl-C (or SIGTERM).

With ``--config`` the router reads a Zenoh JSON5 file (``ops/zenoh/router.json5``);
without it, it listens on ``--listen`` (default ``tcp/127.0.0.1:7447``) with
multicast scouting off.  ``--listen`` also overrides the file's endpoints.
Monitors, recorders and gateways then connect in client mode
(``UTM_ZENOH_MODE=client UTM_ZENOH_CONNECT='["tcp/<host>:7447"]'``).
"""

from __future__ import annotations

import json
import logging
import signal
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer

from utm.errors import DomainError

__all__ = ["app", "router"]

logger = logging.getLogger(__name__)

app = typer.Typer(help="Run a Zenoh router (ops/zenoh/router.json5).")


@app.callback(invoke_without_command=True)
def router(
    config: Annotated[Path | None, typer.Option(help="Zenoh JSON5 configuration file.")] = None,
    listen: Annotated[list[str] | None, typer.Option(help="Endpoint to listen on (repeatable).")] = None,
    run_for: Annotated[
        float | None, typer.Option("--for", min=0.0, help="Stop after this many seconds (default: until Ctrl-C).")
    ] = None,
) -> None:
    """Open a Zenoh session in router mode and keep it open until interrupted."""
    from utm.transport import build_config, load_config_file, open_session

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

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = signal.signal(signal.SIGTERM, on_signal)
    try:
        with open_session(conf) as session:
            endpoints = json.loads(conf.get_json("listen/endpoints"))
            logger.info("zenoh router %s listening on %s", session.zid(), ", ".join(endpoints))
            deadline = None if run_for is None else time.monotonic() + run_for
            try:
                while not stop.wait(0.2):
                    if deadline is not None and time.monotonic() >= deadline:
                        break
            except KeyboardInterrupt:
                pass
    finally:
        signal.signal(signal.SIGTERM, previous)
    logger.info("zenoh router stopped")
