"""Annotated dependency aliases for routes: ``ServicesDep``, ``SessionDep``, ``PrincipalDep``."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Iterator
from typing import Annotated

from fastapi import Depends, Path, Query, Request
from fastapi.security import HTTPBearer
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from utm.api.auth import STREAM_RECHECK_S, Principal
from utm.api.limits import RateLimiter
from utm.api.state import Services
from utm.errors import AuthenticationError, PermissionDeniedError
from utm.registry.db import unit_of_work

__all__ = [
    "ApiKeyBearer",
    "IdPath",
    "LimitQuery",
    "OffsetQuery",
    "PrincipalDep",
    "ServicesDep",
    "SessionDep",
    "WriteSessionDep",
    "bearer_value",
    "get_principal",
    "get_services",
    "get_session",
    "resolve_principal",
    "watch_principal",
]


async def get_services(request: Request) -> Services:
    """The running app's :class:`Services` (set by the lifespan).

    ``async`` on purpose: FastAPI runs a plain ``def`` dependency in the thread pool,
    a hop that cost more than the whole radius computation.
    """
    services: Services = request.app.state.services
    return services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_session(services: ServicesDep) -> Iterator[Session]:
    """One unit of work per request: commits before the response is sent, rolls back on any error."""
    with unit_of_work(services.sessions) as session:
        yield session


# scope="function": the commit happens before the response, so a 2xx means it is stored.
SessionDep = Annotated[Session, Depends(get_session, scope="function")]


async def _write_turn(services: ServicesDep) -> AsyncIterator[None]:
    # An asyncio lock, not a thread lock: waiting requests hold no worker thread, so the
    # thread pool cannot fill up with waiters while the writer needs a thread to finish.
    if services.write_lock is None:
        yield
        return
    async with services.write_lock:
        yield


def get_write_session(
    services: ServicesDep, _turn: Annotated[None, Depends(_write_turn, scope="function")]
) -> Iterator[Session]:
    """A unit of work for a request that writes; on SQLite, one such request at a time per process."""
    with unit_of_work(services.sessions) as session:
        yield session


WriteSessionDep = Annotated[Session, Depends(get_write_session, scope="function")]


async def resolve_principal(services: Services, secret: str) -> Principal:
    """The caller behind a bearer value (API key or access token), through the principal cache.

    :class:`AuthenticationError` for an unknown, revoked, invalid or expired one.
    """
    cache = services.principals
    digest = cache.digest(secret)
    principal = cache.get(digest)
    if principal is None or principal.expired():
        principal = await run_in_threadpool(services.authenticate, secret)
        cache.put(digest, principal)
    return principal


async def watch_principal(services: Services, secret: str, *, every: float = STREAM_RECHECK_S) -> str:
    """Return (with the reason) once the caller behind ``secret`` is no longer valid; for open streams.

    Checks every ``every`` seconds through the cache (a revocation elsewhere is seen within the cache
    TTL), and wakes at the token's expiry.
    """
    while True:
        try:
            principal = await resolve_principal(services, secret)
        except (AuthenticationError, PermissionDeniedError) as exc:
            return str(exc) or "credentials no longer valid"
        wait = every
        if principal.valid_until is not None:
            wait = min(wait, max(0.0, principal.valid_until - time.time()) + 0.01)
        await asyncio.sleep(wait)


def bearer_value(request: Request) -> str:
    """The value of ``Authorization: Bearer <value>``; :class:`AuthenticationError` without one."""
    scheme, _, secret = (request.headers.get("Authorization") or "").partition(" ")
    secret = secret.strip()
    if scheme.lower() != "bearer" or not secret:
        raise AuthenticationError("a bearer API key or access token is required (Authorization: Bearer <value>)")
    return secret


class ApiKeyBearer(HTTPBearer):
    """The caller behind ``Authorization: Bearer <key or token>``; 401 without one or with a bad one.

    A security scheme (so OpenAPI documents it) that resolves the whole principal
    itself: one dependency to solve on the hottest path (``/v1/radius``) instead of three.
    Every request it authenticates counts against the identity's rate limit
    (:mod:`utm.api.limits`; 429 over it), here rather than in one more dependency.
    """

    async def __call__(self, request: Request) -> Principal:  # type: ignore[override]
        services: Services = request.app.state.services
        principal = await resolve_principal(services, bearer_value(request))
        limiter: RateLimiter | None = getattr(request.app.state, "rate_limiter", None)
        if limiter is not None:
            await limiter.check(principal.key_id)
        return principal


get_principal = ApiKeyBearer(
    auto_error=False,
    scheme_name="ApiKey",
    description="An API key (`utm keys create`) or, when the service is configured for them, an OAuth 2 JWT"
    " access token (RS256/ES256, scopes utm.admin, utm.authority, utm.operator, utm.auditor; docs/auth.md):"
    " `Authorization: Bearer <key or token>`.",
)
PrincipalDep = Annotated[Principal, Depends(get_principal)]

MAX_OFFSET = 1_000_000_000
"""Largest ``offset`` accepted: beyond any registry's size, and far inside a database's 64-bit integers."""
OffsetQuery = Annotated[int, Query(ge=0, le=MAX_OFFSET, description="Rows to skip (at most 10^9).")]
LimitQuery = Annotated[int, Query(ge=1, le=1000, description="Page size (at most 1000).")]
IdPath = Annotated[str, Path(min_length=1, max_length=64)]
