"""``utm db``: the registry database (migrations)."""

from __future__ import annotations

from typing import Annotated

import typer
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory

from utm.registry.db import alembic_config, create_engine_for, upgrade_to_head
from utm.settings import Settings

app = typer.Typer(help="Registry database.", no_args_is_help=True)

UrlOption = Annotated[
    str | None,
    typer.Option("--url", help="SQLAlchemy URL; default: UTM_DATABASE_URL or the SQLite file in UTM_DATA_DIR."),
]


def database_url(url: str | None) -> str:
    """``url`` or the configured registry URL."""
    return url or Settings().resolved_database_url()


@app.command("upgrade")
def upgrade(url: UrlOption = None) -> None:
    """Create or migrate the registry schema to the newest revision (safe to repeat)."""
    target = database_url(url)
    upgrade_to_head(target)
    typer.echo(f"registry at head: {_safe(target)}")


@app.command("current")
def current(url: UrlOption = None) -> None:
    """Show the database's revision and the newest one this code ships."""
    engine = create_engine_for(database_url(url))
    try:
        with engine.connect() as conn:
            rev = MigrationContext.configure(conn).get_current_revision()
    finally:
        engine.dispose()
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    typer.echo(f"database: {rev or '(empty)'}  code: {head}")
    if rev != head:
        raise typer.Exit(1)


def _safe(url: str) -> str:
    from sqlalchemy import make_url

    return make_url(url).render_as_string(hide_password=True)
