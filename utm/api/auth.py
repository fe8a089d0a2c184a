"""Who is calling, what each role may do, and a short-lived cache of authenticated callers.

A caller presents ``Authorization: Bearer <value>``: an API key (``utm_...``; the registry stores only
its SHA-256, ``utm.registry.keys``) or an OAuth 2 JWT access token (three dot-separated base64url
segments; verified by ``utm.api.tokens``, its scope gives the role).  Both are rows of one access
table, so both are revoked the same way.  Roles:

=============  ============================================================
``admin``      everything, including operators and keys
``authority``  issues and revokes certificates; reads everything
``operator``   manages its own vehicles and their link declarations;
               reads its own vehicles' data and certificates
``auditor``    reads everything, writes nothing
=============  ============================================================

Every role may use the stateless calculator (``/v1/radius``).

Cache and revocation: an authenticated key is remembered in-process for
:data:`PRINCIPAL_CACHE_TTL_S` seconds, so a hot endpoint does not hash and
query for every request.  Revoking a key through this process's API clears
the cache at once; a key revoked elsewhere (another worker, another process
on the same PostgreSQL) stops working within the TTL.  Unknown keys are never
cached, so a new key works immediately.  A token's principal is never used
after the token expires (:attr:`Principal.valid_until`).

Open streams (the alert SSE stream, the page's WebSockets) check their
caller again every :data:`STREAM_RECHECK_S` through this cache, so a
revoked identity or an expired token loses its streams within
``STREAM_RECHECK_S`` after the revocation is seen, that is at most
``PRINCIPAL_CACHE_TTL_S + STREAM_RECHECK_S`` (6 s) after it.
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from utm.errors import PermissionDeniedError

__all__ = [
    "PRINCIPAL_CACHE_TTL_S",
    "READ_ALL_ROLES",
    "STREAM_RECHECK_S",
    "Principal",
    "PrincipalCache",
    "Role",
    "require_role",
]

Role = Literal["admin", "authority", "operator", "auditor"]
READ_ALL_ROLES: frozenset[str] = frozenset({"admin", "authority", "auditor"})
"""Roles that read every operator's data."""

PRINCIPAL_CACHE_TTL_S = 5.0
"""Longest time a key revoked by another process keeps working (s)."""

STREAM_RECHECK_S = 1.0
"""How often an open stream checks again that its caller is still valid (s)."""

_MAX_CACHED = 10_000


@dataclass(frozen=True, slots=True)
class Principal:
    """An authenticated caller: its identity's id, its role and (for ``operator``) its operator.

    ``key_id`` is the access-table id of the identity, stable across requests: ``key_...`` for an API
    key, ``tok_...`` for the ``iss`` + ``sub`` of access tokens (the same for each of its tokens).
    Per-identity limits and audit fields key on it.
    """

    key_id: str
    role: str
    operator_id: str | None
    valid_until: float | None = None
    """Unix time (s) when the caller's access token stops being accepted; ``None`` for an API key."""

    def expired(self, now: float | None = None) -> bool:
        """Has the caller's token expired (never for an API key)?"""
        return self.valid_until is not None and (time.time() if now is None else now) >= self.valid_until

    def can_read_operator(self, operator_id: str) -> bool:
        """May this caller read data that belongs to ``operator_id``?"""
        return self.role in READ_ALL_ROLES or self.operator_id == operator_id

    def can_manage_operator(self, operator_id: str) -> bool:
        """May this caller change vehicles and link declarations of ``operator_id``?"""
        return self.role == "admin" or (self.role == "operator" and self.operator_id == operator_id)


def require_role(principal: Principal, *roles: str) -> None:
    """Raise :class:`PermissionDeniedError` unless ``principal`` has one of ``roles``."""
    if principal.role not in roles:
        raise PermissionDeniedError(f"role {principal.role!r} may not do this (needs {' or '.join(roles)})")


class PrincipalCache:
    """Thread-safe ``secret digest -> Principal`` map whose entries live ``ttl`` seconds.

    Keys are the SHA-256 of the secret, so raw secrets are not kept in memory.
    """

    def __init__(self, ttl: float = PRINCIPAL_CACHE_TTL_S, clock: Callable[[], float] = time.monotonic) -> None:
        self.ttl = ttl
        self._clock = clock
        self._entries: dict[str, tuple[float, Principal]] = {}
        self._lock = threading.Lock()

    @staticmethod
    def digest(secret: str) -> str:
        """The cache key of ``secret``."""
        return hashlib.sha256(secret.encode("utf-8")).hexdigest()

    def get(self, digest: str) -> Principal | None:
        """The cached principal, or ``None`` when absent or expired."""
        entry = self._entries.get(digest)
        if entry is None:
            return None
        expires, principal = entry
        if self._clock() >= expires:
            with self._lock:
                self._entries.pop(digest, None)
            return None
        return principal

    def put(self, digest: str, principal: Principal) -> None:
        """Remember ``principal`` for ``ttl`` seconds (a zero TTL disables the cache)."""
        if self.ttl <= 0:
            return
        with self._lock:
            if len(self._entries) >= _MAX_CACHED:
                self._entries.clear()
            self._entries[digest] = (self._clock() + self.ttl, principal)

    def clear(self) -> None:
        """Forget every entry (after a revocation in this process)."""
        with self._lock:
            self._entries.clear()
