"""``utm keys``: the access table, API keys and token identities.  ``utm keys create --role admin`` is how a
fresh install gets its first key.

The secret goes to standard output alone (``KEY=$(utm keys create --role
admin)``); everything else goes to standard error.  It is shown once: only
its SHA-256 is stored.
"""

from __future__ import annotations

from typing import Annotated

import typer

from utm.cli.db import UrlOption, database_url
from utm.errors import UtmError
from utm.registry import keys
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head

app = typer.Typer(
    help="The access table: API keys (bearer secrets, stored hashed) and access-token identities (iss + sub).",
    no_args_is_help=True,
)


@app.command("create")
def create(
    role: Annotated[str, typer.Option(help="admin, authority, operator or auditor.")],
    operator: Annotated[str | None, typer.Option("--operator", help="Operator id (operator keys only).")] = None,
    label: Annotated[str, typer.Option(help="What the key is for.")] = "",
    url: UrlOption = None,
) -> None:
    """Create a key and print its secret once.  Migrates the registry first if needed."""
    target = database_url(url)
    upgrade_to_head(target)
    engine = create_engine_for(target)
    try:
        with unit_of_work(session_factory(engine)) as s:
            row, secret = keys.create_api_key(s, role=role, operator_id=operator, label=label)
    except UtmError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    finally:
        engine.dispose()
    typer.echo(f"created {row.role} key {row.id}; the secret below is shown only now", err=True)
    typer.echo(secret)


@app.command("list")
def list_keys(url: UrlOption = None) -> None:
    """List keys and token identities (never a secret)."""
    engine = create_engine_for(database_url(url))
    try:
        with session_factory(engine)() as s:
            offset = 0
            while True:
                rows, total = keys.list_api_keys(s, offset=offset, limit=500)
                for k in rows:
                    state = f"revoked {k.revoked_at.isoformat()}" if k.revoked_at else "active"
                    typer.echo(f"{k.id}\t{k.role}\t{k.operator_id or '-'}\t{state}\t{k.label}")
                offset += len(rows)
                if not rows or offset >= total:
                    break
    finally:
        engine.dispose()


@app.command("revoke")
def revoke(
    key_id: Annotated[str, typer.Argument(help="Key or token identity id, e.g. key_0123abcd... or tok_...")],
    url: UrlOption = None,
) -> None:
    """Revoke a key, or a token identity, from now on."""
    engine = create_engine_for(database_url(url))
    try:
        with unit_of_work(session_factory(engine)) as s:
            keys.revoke_key(s, key_id=key_id)
    except UtmError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    finally:
        engine.dispose()
    typer.echo(f"revoked {key_id}")


@app.command("revoke-token")
def revoke_token(
    issuer: Annotated[str, typer.Option(help="The tokens' iss, exactly as they carry it.")],
    subject: Annotated[str, typer.Option(help="The tokens' sub.")],
    url: UrlOption = None,
) -> None:
    """Revoke every access token of one subject, expired or not (it must have called once)."""
    engine = create_engine_for(database_url(url))
    try:
        with unit_of_work(session_factory(engine)) as s:
            row = keys.revoke_token_subject(s, issuer=issuer, subject=subject)
    except UtmError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    finally:
        engine.dispose()
    typer.echo(f"revoked {row.id} (sub={subject} iss={issuer})")
