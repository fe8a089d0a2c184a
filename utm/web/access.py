"""Who is watching: the key behind a WebSocket, and what that viewer may see.

The page authenticates like every API call — a bearer API key or access
token — but a browser cannot set headers on a WebSocket, so the key travels
as the first message (``{"type": "auth", "key": ...}``), never in the URL
(URLs end up in access logs).  Visibility follows the API's rules (:mod:`utm.api.access`,
:mod:`utm.monitor.api`):

- read-all roles (admin, authority, auditor) see every track, alert, conflict and radius;
- an operator sees every track's position (the broadcasts are public, like
  Remote ID), its own fleet flagged, and only the alerts, conflicts and
  certified radii of pairs with one of its vehicles;
- replays of recordings hold every operator's data: read-all roles only.
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import select
from starlette.concurrency import run_in_threadpool

from utm.api.auth import READ_ALL_ROLES, Principal
from utm.api.deps import resolve_principal
from utm.api.state import Services
from utm.api.tokens import MAX_TOKEN_LENGTH
from utm.errors import AuthenticationError, PermissionDeniedError
from utm.registry.db import unit_of_work
from utm.registry.models import Vehicle

__all__ = ["Viewer", "authenticate", "load_viewer", "require_replay"]


async def authenticate(services: Services, secret: object) -> Principal:
    """The principal behind ``secret`` (cached like the API's bearer values).

    :class:`AuthenticationError` if none; :class:`PermissionDeniedError` for a token without a utm role.
    """
    if not isinstance(secret, str) or not secret or len(secret) > MAX_TOKEN_LENGTH:
        raise AuthenticationError('an API key is required as the first message: {"type": "auth", "key": ...}')
    return await resolve_principal(services, secret)


@dataclass(frozen=True)
class Viewer:
    """An authenticated watcher: ``own`` is its operator's vehicle ids, ``None`` for a read-all role."""

    principal: Principal
    own: frozenset[str] | None

    @property
    def sees_all(self) -> bool:
        return self.own is None

    @property
    def key(self) -> str | None:
        """What its view depends on: ``None`` for read-all roles, else the operator id."""
        return None if self.own is None else (self.principal.operator_id or "")

    def sees_pair(self, ownship_id: str, obstacle_id: str | None) -> bool:
        """May this viewer see alerts, conflicts and radii of the pair ``ownship <- obstacle``?"""
        own = self.own
        return own is None or ownship_id in own or (obstacle_id is not None and obstacle_id in own)


def _own_vehicles(services: Services, operator_id: str | None) -> frozenset[str]:
    with unit_of_work(services.sessions) as s:
        return frozenset(s.scalars(select(Vehicle.id).where(Vehicle.operator_id == operator_id)))


async def load_viewer(services: Services, principal: Principal) -> Viewer:
    """The :class:`Viewer` of ``principal`` (its fleet read from the registry now)."""
    if principal.role in READ_ALL_ROLES:
        return Viewer(principal, None)
    return Viewer(principal, await run_in_threadpool(_own_vehicles, services, principal.operator_id))


def require_replay(principal: Principal) -> None:
    """Recordings hold every operator's data: only read-all roles may list or replay them."""
    if principal.role not in READ_ALL_ROLES:
        raise PermissionDeniedError(f"role {principal.role!r} may not read recordings (admin, authority or auditor)")
