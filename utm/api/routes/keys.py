"""``/v1/keys``: API keys (admin only).  A secret is returned once, at creation."""

from __future__ import annotations

from fastapi import APIRouter, BackgroundTasks

from utm.api.auth import require_role
from utm.api.deps import IdPath, LimitQuery, OffsetQuery, PrincipalDep, ServicesDep, SessionDep, WriteSessionDep
from utm.api.models import KeyCreate, KeyCreated, KeyOut, Page
from utm.api.problems import PROBLEM_RESPONSES
from utm.registry import keys

__all__ = ["router"]

router = APIRouter(prefix="/v1/keys", tags=["keys"], responses=PROBLEM_RESPONSES)


@router.post("", status_code=201, summary="Create an API key (admin)")
def create_key(body: KeyCreate, principal: PrincipalDep, session: WriteSessionDep) -> KeyCreated:
    """A new key of ``body.role``; its ``secret`` is in this response only."""
    require_role(principal, "admin")
    row, secret = keys.create_api_key(session, role=body.role, operator_id=body.operator_id, label=body.label)
    return KeyCreated.model_validate({**KeyOut.model_validate(row).model_dump(), "secret": secret})


@router.get("", summary="List API keys (admin)")
def list_keys(
    principal: PrincipalDep, session: SessionDep, offset: OffsetQuery = 0, limit: LimitQuery = 100
) -> Page[KeyOut]:
    """A page of keys, oldest first; secrets are never shown."""
    require_role(principal, "admin")
    rows, total = keys.list_api_keys(session, offset=offset, limit=limit)
    return Page(items=[KeyOut.model_validate(r) for r in rows], total=total, offset=offset, limit=limit)


@router.get("/{key_id}", summary="One API key (admin)")
def get_key(key_id: IdPath, principal: PrincipalDep, session: SessionDep) -> KeyOut:
    """Key ``key_id``; 404 if unknown."""
    require_role(principal, "admin")
    return KeyOut.model_validate(keys.get_api_key(session, key_id=key_id))


@router.post("/{key_id}/revoke", summary="Revoke an API key (admin)")
def revoke_key(
    key_id: IdPath, principal: PrincipalDep, session: WriteSessionDep, services: ServicesDep, after: BackgroundTasks
) -> KeyOut:
    """Revoke from now on; this process forgets cached keys at once, other processes within the cache TTL."""
    require_role(principal, "admin")
    row = keys.revoke_key(session, key_id=key_id)
    services.principals.clear()
    # Again once the revocation is committed, in case a request cached the key in between.
    after.add_task(services.principals.clear)
    return KeyOut.model_validate(row)
