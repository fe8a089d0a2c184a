"""``utm signing``: the deployment's certificate-signing keys (docs/certificates.md, "Keys and rotation").

``init`` creates the key directory with a first key, ``rotate`` makes a new
current key (the old one stays published), ``retire`` stops publishing a
previous key once every certificate it signed has expired (the registry says
when), ``list`` shows them, ``jwks`` prints the public JWK Set for
verifiers that get it out of band, ``backfill`` signs certificates issued
before signing existed.  The directory is ``--keys-dir``, else
``UTM_SIGNING_KEYS_DIR``, else ``<UTM_DATA_DIR>/signing``.  A running
service picks up a rotation within a second.
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Annotated

import typer

from utm.cli.db import UrlOption, database_url
from utm.registry.db import create_engine_for, session_factory, unit_of_work
from utm.registry.signatures import last_expiry_signed_by, sign_unsigned
from utm.settings import Settings
from utm.signing import keyring
from utm.signing.errors import KeyringError
from utm.signing.jws import KeyringSigner
from utm.signing.settings import SigningSettings

app = typer.Typer(
    help="Certificate-signing keys (ES256): init, rotate, retire, list, jwks, backfill.", no_args_is_help=True
)

KeysDirOption = Annotated[
    Path | None,
    typer.Option("--keys-dir", help="Key directory; default UTM_SIGNING_KEYS_DIR or <UTM_DATA_DIR>/signing."),
]


def keys_dir(path: Path | None) -> Path:
    """``path`` or the configured key directory."""
    return path if path is not None else SigningSettings().resolved_keys_dir(Settings())


def _fail(exc: Exception, code: int = 2) -> typer.Exit:
    typer.echo(f"error: {exc}", err=True)
    return typer.Exit(code)


@app.command("init")
def init(directory: KeysDirOption = None) -> None:
    """Create the key directory (0700) with a first current key (0600); refuses if one is there."""
    target = keys_dir(directory)
    try:
        ring = keyring.init(target)
    except KeyringError as exc:
        raise _fail(exc) from None
    typer.echo(f"created {target} with current key {ring.current.kid} ({ring.current.alg})")


@app.command("rotate")
def rotate(directory: KeysDirOption = None) -> None:
    """A new current key; the old one becomes previous (still published, signs nothing new)."""
    target = keys_dir(directory)
    try:
        old = keyring.load(target).current.kid
        ring = keyring.rotate(target)
    except KeyringError as exc:
        raise _fail(exc) from None
    typer.echo(f"current key {ring.current.kid}; previous key {old} stays published until its certificates expire")


@app.command("retire")
def retire(
    kid: Annotated[
        str | None, typer.Argument(help="A previous key; default: every previous key that may retire.")
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Retire even though certificates it signed are still valid.")
    ] = False,
    directory: KeysDirOption = None,
    url: UrlOption = None,
) -> None:
    """Stop publishing previous keys whose certificates have all expired, and delete their private keys.

    Exit 1 if a named key still has certificates in their validity window (unless ``--force``).
    """
    target = keys_dir(directory)
    try:
        ring = keyring.load(target)
    except KeyringError as exc:
        raise _fail(exc) from None
    previous = [r.kid for r in ring.records if r.state == "previous"]
    if kid is not None and kid not in previous:
        raise _fail(
            KeyringError(f"{kid!r} is not a previous key of {target} (previous: {', '.join(previous) or 'none'})")
        )
    candidates = [kid] if kid is not None else previous
    now = dt.datetime.now(dt.UTC)
    engine = create_engine_for(database_url(url))
    blocked = False
    try:
        with session_factory(engine)() as session:
            for k in candidates:
                last = last_expiry_signed_by(session, kid=k)
                if last is not None and last > now and not force:
                    typer.echo(f"key {k} stays: a certificate it signed is valid until {last.isoformat()}")
                    blocked = True
                    continue
                keyring.retire(target, k, now=now)
                typer.echo(
                    f"retired key {k}" + ("" if last is None else f" (its last certificate expires {last.isoformat()})")
                )
    except KeyringError as exc:
        raise _fail(exc) from None
    finally:
        engine.dispose()
    if not candidates:
        typer.echo("no previous key to retire")
    if blocked and kid is not None:
        raise typer.Exit(1)


@app.command("list")
def list_keys(directory: KeysDirOption = None) -> None:
    """Every key: kid, algorithm, state, created, deactivated, retired."""
    try:
        ring = keyring.load(keys_dir(directory))
    except KeyringError as exc:
        raise _fail(exc) from None
    for r in ring.records:
        times = [r.created_at.isoformat(), *(t.isoformat() if t else "-" for t in (r.deactivated_at, r.retired_at))]
        typer.echo("\t".join([r.kid, r.alg, r.state, *times]))


@app.command("jwks")
def jwks(directory: KeysDirOption = None) -> None:
    """Print the public JWK Set (what /.well-known/jwks.json serves)."""
    try:
        ring = keyring.load(keys_dir(directory))
    except KeyringError as exc:
        raise _fail(exc) from None
    typer.echo(json.dumps(ring.jwks(), indent=2))


@app.command("backfill")
def backfill(directory: KeysDirOption = None, url: UrlOption = None) -> None:
    """Sign the valid, unexpired certificates issued before signing existed (they have no JWS yet)."""
    target = keys_dir(directory)
    engine = create_engine_for(database_url(url))
    try:
        signer = KeyringSigner(target, issuer=SigningSettings().resolved_issuer(Settings())).signer()
        with unit_of_work(session_factory(engine)) as session:
            n = sign_unsigned(session, signer=signer)
    except KeyringError as exc:
        raise _fail(exc) from None
    finally:
        engine.dispose()
    typer.echo(f"signed {n} certificate(s) with key {signer.kid}")
