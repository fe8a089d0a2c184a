"""The access table: API keys (bearer secrets stored as SHA-256 hashes) and access-token identities.

Repositories never commit.

A secret is ``utm_`` + :func:`secrets.token_urlsafe` (256 bits); it is
returned once by :func:`create_api_key` and never stored.  Looking a key up
by the hash of the presented secret leaks nothing useful through timing:
the attacker controls the secret, not its hash.  There is no default key:
a fresh install gets its first admin key from ``utm keys create --role
admin`` (or :func:`ensure_bootstrap_admin_key` with an operator-chosen
secret).

An OAuth 2 access token (:mod:`utm.api.tokens`) names its identity by
``iss`` + ``sub``; :func:`record_token_identity` gives that identity a row
(id ``tok_...``) the first time one of its tokens is accepted, and
:func:`revoke_key` revokes it like a key: every token of the subject is
refused from then on, expired or not.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import secrets
from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from utm.errors import ConflictError, DomainError, NotFoundError
from utm.registry._common import conflict_on_integrity, now_utc, paginate
from utm.registry.models import ROLES, ApiKey, Operator

__all__ = [
    "SECRET_PREFIX",
    "TOKEN_ID_PREFIX",
    "Principal",
    "authenticate",
    "create_api_key",
    "ensure_bootstrap_admin_key",
    "find_token_identity",
    "get_api_key",
    "hash_secret",
    "list_api_keys",
    "record_token_identity",
    "revoke_key",
    "revoke_token_subject",
]

SECRET_PREFIX = "utm_"
"""Every secret starts with this, so leaked keys are easy to scan for."""

TOKEN_ID_PREFIX = "tok_"
"""Ids of access-token identities (API keys' ids start with ``key_``)."""

MIN_SECRET_LENGTH = 32
"""Shortest secret :func:`ensure_bootstrap_admin_key` accepts (prefix included)."""


@dataclass(frozen=True)
class Principal:
    """Who a request acts as: the key's id, its role and (for ``operator``) its operator."""

    key_id: str
    role: str
    operator_id: str | None


def hash_secret(secret: str) -> str:
    """SHA-256 hex digest of ``secret`` (what the registry stores)."""
    return hashlib.sha256(secret.encode("utf-8")).hexdigest()


def _check_role(role: str, operator_id: str | None) -> None:
    if role not in ROLES:
        raise DomainError("role", f"must be one of {', '.join(ROLES)}, got {role!r}")
    if role == "operator" and operator_id is None:
        raise DomainError("operator_id", "an operator key must name its operator")
    if role != "operator" and operator_id is not None:
        raise DomainError("operator_id", f"only operator keys belong to an operator, not {role} keys")


def _new_key(
    session: Session, *, secret: str, role: str, operator_id: str | None, label: str, now: dt.datetime | None
) -> ApiKey:
    _check_role(role, operator_id)
    if operator_id is not None and session.get(Operator, operator_id) is None:
        raise NotFoundError("operator", operator_id)
    if not isinstance(label, str) or len(label) > 200:
        raise DomainError("label", "must be a string of at most 200 characters")
    row = ApiKey(
        id=f"key_{secrets.token_hex(8)}",
        key_hash=hash_secret(secret),
        role=role,
        operator_id=operator_id,
        label=label,
        created_at=now_utc(now),
    )
    with conflict_on_integrity(session, "an API key with this secret already exists"):
        session.add(row)
    return row


def create_api_key(
    session: Session,
    *,
    role: str,
    operator_id: str | None = None,
    label: str = "",
    now: dt.datetime | None = None,
) -> tuple[ApiKey, str]:
    """A new key and its plaintext secret, which is shown once and cannot be recovered."""
    secret = SECRET_PREFIX + secrets.token_urlsafe(32)
    row = _new_key(session, secret=secret, role=role, operator_id=operator_id, label=label, now=now)
    return row, secret


def authenticate(session: Session, *, secret: str, now: dt.datetime | None = None) -> Principal | None:
    """The principal of an unrevoked key with this secret, or ``None``."""
    if not isinstance(secret, str) or not secret.startswith(SECRET_PREFIX):
        return None
    row = session.scalars(select(ApiKey).where(ApiKey.key_hash == hash_secret(secret))).first()
    if row is None or (row.revoked_at is not None and row.revoked_at <= now_utc(now)):
        return None
    return Principal(key_id=row.id, role=row.role, operator_id=row.operator_id)


def _token_label(issuer: str, subject: str) -> str:
    return f"token sub={subject} iss={issuer}"[:200]


def find_token_identity(session: Session, *, issuer: str, subject: str) -> ApiKey | None:
    """The access-table row of the token identity ``issuer`` + ``subject``, or ``None`` if never seen."""
    return session.scalars(select(ApiKey).where(ApiKey.issuer == issuer, ApiKey.subject == subject)).first()


def record_token_identity(
    session: Session,
    *,
    issuer: str,
    subject: str,
    role: str,
    operator_id: str | None,
    now: dt.datetime | None = None,
) -> ApiKey:
    """Insert the identity, or update its role and operator to what its latest token grants.

    A revoked identity is returned unchanged.  :class:`NotFoundError` for an unregistered operator;
    :class:`ConflictError` if another transaction inserted the same identity first (read it again).
    """
    _check_role(role, operator_id)
    if operator_id is not None and session.get(Operator, operator_id) is None:
        raise NotFoundError("operator", operator_id)
    row = find_token_identity(session, issuer=issuer, subject=subject)
    if row is None:
        row = ApiKey(
            id=f"{TOKEN_ID_PREFIX}{secrets.token_hex(8)}",
            key_hash=None,
            issuer=issuer,
            subject=subject,
            role=role,
            operator_id=operator_id,
            label=_token_label(issuer, subject),
            created_at=now_utc(now),
        )
        with conflict_on_integrity(session, "this token identity was recorded concurrently"):
            session.add(row)
    elif row.revoked_at is None and (row.role, row.operator_id) != (role, operator_id):
        row.role, row.operator_id = role, operator_id
        session.flush()
    return row


def revoke_token_subject(session: Session, *, issuer: str, subject: str, now: dt.datetime | None = None) -> ApiKey:
    """Revoke the token identity ``issuer`` + ``subject`` (:class:`NotFoundError` if it never called)."""
    row = find_token_identity(session, issuer=issuer, subject=subject)
    if row is None:
        raise NotFoundError("token identity", f"sub={subject} iss={issuer}")
    return revoke_key(session, key_id=row.id, now=now)


def get_api_key(session: Session, *, key_id: str) -> ApiKey:
    """The key row (never its secret), or :class:`NotFoundError`."""
    row = session.get(ApiKey, key_id)
    if row is None:
        raise NotFoundError("api key", key_id)
    return row


def list_api_keys(session: Session, *, offset: int = 0, limit: int = 100) -> tuple[list[ApiKey], int]:
    """A page of keys ordered by creation, and the total."""
    return paginate(session, select(ApiKey).order_by(ApiKey.created_at, ApiKey.id), offset=offset, limit=limit)


def revoke_key(session: Session, *, key_id: str, now: dt.datetime | None = None) -> ApiKey:
    """Revoke a key or token identity from ``now`` on; :class:`ConflictError` if it is already revoked."""
    row = get_api_key(session, key_id=key_id)
    if row.revoked_at is not None:
        raise ConflictError(f"api key {key_id!r} is already revoked")
    row.revoked_at = now_utc(now)
    session.flush()
    return row


def ensure_bootstrap_admin_key(
    session: Session, *, secret: str, label: str = "bootstrap", now: dt.datetime | None = None
) -> ApiKey | None:
    """Install an operator-chosen admin secret (e.g. from ``UTM_BOOTSTRAP_ADMIN_KEY``) on a fresh install.

    Does nothing and returns ``None`` when an unrevoked admin key already
    exists, so restarting with the variable still set neither fails nor
    adds keys.  The secret must start with ``utm_`` and be at least 32
    characters: there is no default.
    """
    if not isinstance(secret, str) or not secret.startswith(SECRET_PREFIX) or len(secret) < MIN_SECRET_LENGTH:
        raise DomainError(
            "bootstrap_admin_key", f"must start with {SECRET_PREFIX!r} and have at least {MIN_SECRET_LENGTH} characters"
        )
    existing = session.scalars(
        select(ApiKey.id).where(ApiKey.role == "admin", ApiKey.key_hash.is_not(None), ApiKey.revoked_at.is_(None))
    ).first()
    if existing is not None:
        return None
    return _new_key(session, secret=secret, role="admin", operator_id=None, label=label, now=now)
