"""Annotated dependency aliases for routes: ``ServicesDep``, ``SessionDep``, ``PrincipalDep``."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Path, Query, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from utm.api.auth import Principal
from utm.api.state import Services
from utm.errors import AuthenticationError
from utm.registry.db import unit_of_work

__all__ = [
    "IdPath",
    "LimitQuery",
    "OffsetQuery",
    "PrincipalDep",
    "ServicesDep",
    "SessionDep",
    "get_principal",
    "get_services",
    "get_session",
]

_bearer = HTTPBearer(
    auto_error=False,
    scheme_name="ApiKey",
    description="An API key: `Authorization: Bearer <key>` (create one with `utm keys create`).",
)


def get_services(request: Request) -> Services:
    """The running app's :class:`Services` (set by the lifespan)."""
    services: Services = request.app.state.services
    return services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_session(services: ServicesDep) -> Iterator[Session]:
    """One unit of work per request: commits before the response is sent, rolls back on any error."""
    with unit_of_work(services.sessions) as session:
        yield session


# scope="function": the commit happens before the response, so a 2xx means it is stored.
SessionDep = Annotated[Session, Depends(get_session, scope="function")]


async def get_principal(
    services: ServicesDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> Principal:
    """The caller behind the bearer key; 401 without one or with an unknown or revoked one."""
    if credentials is None or not credentials.credentials:
        raise AuthenticationError("a bearer API key is required (Authorization: Bearer <key>)")
    cache = services.principals
    digest = cache.digest(credentials.credentials)
    principal = cache.get(digest)
    if principal is None:
        principal = await run_in_threadpool(services.authenticate, credentials.credentials)
        cache.put(digest, principal)
    return principal


PrincipalDep = Annotated[Principal, Depends(get_principal)]

OffsetQuery = Annotated[int, Query(ge=0, description="Rows to skip.")]
LimitQuery = Annotated[int, Query(ge=1, le=1000, description="Page size (at most 1000).")]
IdPath = Annotated[str, Path(min_length=1, max_length=64)]
