"""``/v1/vehicles/{id}/links``: a broadcaster's link statistics, declared and measured.

Operators declare their own vehicles' links (admin any); every reader sees the
history.  Declaring anew supersedes the certificates that used the old
declaration (those where this vehicle is the obstacle).  Measured rows are
written by the conflict monitor through the registry, not through this API.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query

from utm.api.access import readable_vehicle, writable_vehicle
from utm.api.deps import IdPath, LimitQuery, OffsetQuery, PrincipalDep, SessionDep, WriteSessionDep
from utm.api.models import LinkCurrent, LinkDeclare, LinkOut, Page
from utm.api.problems import PROBLEM_RESPONSES
from utm.registry import links

__all__ = ["router"]

router = APIRouter(prefix="/v1/vehicles/{vehicle_id}/links", tags=["links"], responses=PROBLEM_RESPONSES)


@router.post("", status_code=201, summary="Declare the vehicle's link statistics (its operator, or admin)")
def declare_link(vehicle_id: IdPath, body: LinkDeclare, principal: PrincipalDep, session: WriteSessionDep) -> LinkOut:
    """Append a declaration; it becomes the current one that certification uses."""
    writable_vehicle(session, principal, vehicle_id)
    row = links.declare_link(
        session,
        vehicle_id=vehicle_id,
        T_s=body.T_s,
        tau_dm=body.tau_dm,
        theta_m=body.theta_m,
        b_o=body.b_o,
        v_bo=body.v_bo,
        source=body.source or f"key {principal.key_id}",
        observed_at=body.observed_at,
    )
    return LinkOut.model_validate(row)


@router.get("", summary="Link history, newest first")
def list_links(
    vehicle_id: IdPath,
    principal: PrincipalDep,
    session: SessionDep,
    origin: Annotated[Literal["declared", "measured"] | None, Query(description="Only this origin.")] = None,
    offset: OffsetQuery = 0,
    limit: LimitQuery = 100,
) -> Page[LinkOut]:
    """A page of declared and measured rows of the vehicle (deleted vehicles keep their history)."""
    readable_vehicle(session, principal, vehicle_id, include_deleted=True)
    rows, total = links.list_links(session, vehicle_id=vehicle_id, origin=origin, offset=offset, limit=limit)
    return Page(items=[LinkOut.model_validate(r) for r in rows], total=total, offset=offset, limit=limit)


@router.get("/current", summary="Current declaration and latest measurement")
def current_link(vehicle_id: IdPath, principal: PrincipalDep, session: SessionDep) -> LinkCurrent:
    """The declaration in use (``null`` if none yet) and the newest measured row (``null`` if none)."""
    readable_vehicle(session, principal, vehicle_id, include_deleted=True)
    declared = links.current_declared_link(session, vehicle_id=vehicle_id)
    measured, _ = links.list_links(session, vehicle_id=vehicle_id, origin="measured", offset=0, limit=1)
    return LinkCurrent(
        declared=None if declared is None else LinkOut.model_validate(declared),
        measured=LinkOut.model_validate(measured[0]) if measured else None,
    )
