"""Root of the ``utm`` command: the sub-command groups, imported only when invoked, and logging.

Each group lives in its own module (``utm.cli.<module>``, a ``typer.Typer`` named ``app``; ``run`` is one
command).  Importing all of them costs about 2 s (the API, the registry, the simulator, SciPy...), which every
``utm router`` restart paid; :class:`LazyGroup` imports a module the first time its name is looked up, so
``utm router`` imports the router's module alone.  ``utm --help`` still imports every group for its one-line
help.  ``bench/bench_failover.py`` measures the start-up of ``python -m utm router --help`` against importing
every group (the eager start-up) in the same run.
"""

from __future__ import annotations

import importlib
import logging
from typing import Annotated

import typer
from typer import _click as click  # typer's own (vendored) click, whose classes TyperGroup uses
from typer.core import TyperGroup

__all__ = ["COMMANDS", "LazyGroup", "app", "main"]

COMMANDS: dict[str, tuple[str, str]] = {
    "schemas": ("utm.cli.schemas", "app"),
    "db": ("utm.cli.db", "app"),
    "keys": ("utm.cli.keys", "app"),
    "paper": ("utm.cli.paper", "app"),
    "serve": ("utm.cli.serve", "app"),
    "router": ("utm.cli.router", "app"),
    "bus": ("utm.cli.bus", "app"),
    "record": ("utm.cli.record", "app"),
    "audit": ("utm.cli.audit", "app"),
    "monitor": ("utm.cli.monitor", "app"),
    "sim": ("utm.cli.sim", "app"),
    "bridge": ("utm.cli.bridge", "app"),
    "signing": ("utm.cli.signing", "app"),
    "certificates": ("utm.cli.certificates", "app"),
    "cluster": ("utm.cli.cluster", "app"),
    "run": ("utm.cli.run", "run"),
}
"""Sub-command name -> (module, attribute): a ``typer.Typer`` group, or a function for a single command."""


class LazyGroup(TyperGroup):
    """A click group whose sub-commands are built from :data:`COMMANDS` when first looked up."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [*super().list_commands(ctx), *COMMANDS]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return super().get_command(ctx, cmd_name)
        if cmd_name not in self.commands:
            module, attribute = COMMANDS[cmd_name]
            target = getattr(importlib.import_module(module), attribute)
            if isinstance(target, typer.Typer):
                command: click.Command = typer.main.get_group(target)  # a group even with one command
            else:
                single = typer.Typer()
                single.command(cmd_name)(target)
                command = typer.main.get_command(single)
            command.name = cmd_name
            self.commands[cmd_name] = command
        return self.commands[cmd_name]


app = typer.Typer(
    cls=LazyGroup,
    help="utm: certified safety radii for UAV pairs, a registry, an API and a live monitor.",
    no_args_is_help=True,
)


@app.callback()
def _root(verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Debug logging.")] = False) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )


def main() -> None:
    app()
