"""``utm certificates verify FILE``: check a certificate offline (docs/certificates.md, "Verifying").

FILE holds the compact JWS (``GET /v1/certifications/{id}/jws``), or the
certificate's JSON with its ``jws`` field (``GET /v1/certifications/{id}``),
or a format 2 document (``/jws`` of a certificate issued in a batch);
``-`` reads standard input.  The JWK Set and the revocation list are files
or URLs; without ``--jwks`` the local deployment's keyring is used.

Exit status: 0 valid, 1 invalid (the reason is printed), 2 usage error
(unreadable file, JWK Set or revocation list, bad ``--at``).
"""

from __future__ import annotations

import datetime as dt
import json
import sys
from pathlib import Path
from typing import Annotated, Any

import httpx
import typer

from utm.cli.signing import keys_dir
from utm.errors import DomainError
from utm.signing import keyring
from utm.signing.errors import KeyringError
from utm.signing.verify import RevocationList, read_revocation_list
from utm.signing.verify_batch import is_batch_document, verify_document

app = typer.Typer(help="Certificates: verify one offline.", no_args_is_help=True)

FETCH_TIMEOUT_S = 10.0


class _UsageError(Exception):
    pass


def _read(source: str, what: str) -> str:
    """The text of a file, ``-`` (stdin) or an http(s) URL."""
    try:
        if source.startswith(("http://", "https://")):
            r = httpx.get(source, timeout=FETCH_TIMEOUT_S, follow_redirects=True)
            r.raise_for_status()
            return r.text
        if source == "-":
            return sys.stdin.read()
        return Path(source).read_text()
    except (OSError, UnicodeDecodeError, httpx.HTTPError) as exc:
        raise _UsageError(f"cannot read the {what} from {source}: {exc}") from None


def _token(text: str) -> str:
    text = text.strip()
    if not text:
        raise _UsageError("the certificate file is empty")
    if text.startswith("{"):
        try:
            doc = json.loads(text)
        except ValueError as exc:
            raise _UsageError(f"the certificate file is neither a JWS nor JSON: {exc}") from None
        if is_batch_document(text):
            return text  # format 2: the document itself is what is verified
        jws = doc.get("jws") if isinstance(doc, dict) else None
        if not isinstance(jws, str):
            raise _UsageError("the certificate JSON has no 'jws' field (was it issued unsigned?)")
        return jws
    return text


def _jwks(source: str | None) -> tuple[dict[str, Any], str]:
    if source is None:
        directory = keys_dir(None)
        try:
            return keyring.load(directory).jwks(), f"the local keyring {directory}"
        except KeyringError as exc:
            raise _UsageError(f"no --jwks given and no local keyring: {exc}") from None
    try:
        doc = json.loads(_read(source, "JWK Set"))
    except ValueError as exc:
        raise _UsageError(f"the JWK Set at {source} is not JSON: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("keys"), list):
        raise _UsageError(f"{source} is not a JWK Set (no 'keys' list)")
    return doc, source


def _at(value: str | None) -> dt.datetime:
    if value is None or value == "now":
        return dt.datetime.now(dt.UTC)
    try:
        t = dt.datetime.fromisoformat(value)
    except ValueError:
        raise _UsageError(f"--at {value!r}: not an ISO 8601 time") from None
    if t.tzinfo is None:
        raise _UsageError(f"--at {value!r}: give a zone (e.g. 2026-06-01T12:00:00Z)")
    return t.astimezone(dt.UTC)


@app.command("verify")
def verify(
    file: Annotated[
        str,
        typer.Argument(
            help="The certificate: a JWS, its JSON with a 'jws' field, or a format 2 document; '-' for stdin."
        ),
    ],
    jwks: Annotated[
        str | None, typer.Option("--jwks", help="JWK Set file or URL (e.g. https://uss.example/.well-known/jwks.json).")
    ] = None,
    revocations: Annotated[
        str | None,
        typer.Option("--revocations", help="Signed revocation list file or URL (/v1/certifications/revoked)."),
    ] = None,
    at: Annotated[
        str | None, typer.Option("--at", help="Check at this ISO 8601 time with a zone; default now.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the verdict as JSON.")] = False,
) -> None:
    """Signature (kid lookup), formula and version, radius recomputed from the inputs, validity, revocation."""
    try:
        when = _at(at)
        token = _token(_read(file, "certificate"))
        keys, keys_from = _jwks(jwks)
        rl_text = None if revocations is None else _read(revocations, "revocation list").strip()
    except _UsageError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    rl: RevocationList | None = None
    rl_error = None
    if rl_text is not None:
        try:
            rl = read_revocation_list(rl_text, keys)
        except DomainError as exc:
            rl_error = f"cannot check revocation: {exc.message}"
    verdict = verify_document(token, keys, at=when, revocations=rl)
    valid = verdict.valid and rl_error is None
    reason = verdict.reason if verdict.reason is not None else rl_error
    claims = verdict.claims or {}
    if as_json:
        checks: list[dict[str, Any]] = [{"name": c.name, "ok": c.ok, "detail": c.detail} for c in verdict.checks]
        if rl_error is not None:
            checks.append({"name": "revocation", "ok": False, "detail": rl_error})
        out = {
            "valid": valid,
            "reason": reason,
            "at": when.isoformat(),
            "kid": verdict.kid,
            "jwks": keys_from,
            "checks": checks,
            "claims": verdict.claims,
        }
        typer.echo(json.dumps(out, indent=2))
    else:
        if claims:
            typer.echo(
                f"certificate {claims.get('jti')} ({claims.get('ownship_id')} <- {claims.get('obstacle_id')}), "
                f"issuer {claims.get('iss')}, r_s + r_o = {claims.get('r_s_plus_r_o')} m"
            )
        typer.echo(f"keys from {keys_from}; checked at {when.isoformat()}")
        for c in verdict.checks:
            typer.echo(f"  {'ok  ' if c.ok else 'FAIL'}  {c.name:<10}  {c.detail}")
        if rl_error is not None:
            typer.echo(f"  FAIL  {'revocation':<10}  {rl_error}")
        typer.echo("VALID" if valid else f"INVALID: {reason}")
    raise typer.Exit(0 if valid else 1)
