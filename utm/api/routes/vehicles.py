"""``/v1/vehicles``: register, read, update, list and delete vehicles.

Operators manage their own vehicles; admin manages all; authority and auditor read.
Changing or deleting a vehicle supersedes every certificate that used it; a transfer to another
operator (admin) does not, since no certified number depends on the operator.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response

from utm.api.access import readable_vehicle, writable_vehicle
from utm.api.auth import READ_ALL_ROLES, require_role
from utm.api.deps import IdPath, LimitQuery, OffsetQuery, PrincipalDep, SessionDep, WriteSessionDep
from utm.api.models import (
    MAX_VERSION,
    Page,
    VehicleCreate,
    VehicleOut,
    VehicleParameters,
    VehicleTransfer,
    VehicleUpdate,
)
from utm.api.problems import PROBLEM_RESPONSES
from utm.errors import DomainError, PermissionDeniedError
from utm.registry import vehicles

__all__ = ["router"]

router = APIRouter(prefix="/v1/vehicles", tags=["vehicles"], responses=PROBLEM_RESPONSES)

_PARAMETERS = tuple(VehicleParameters.model_fields)


@router.post("", status_code=201, summary="Register a vehicle (its operator, or admin)")
def create_vehicle(body: VehicleCreate, principal: PrincipalDep, session: WriteSessionDep) -> VehicleOut:
    """Register ``body.id``; 409 if the id exists or existed, 404 for an unknown operator."""
    require_role(principal, "admin", "operator")
    operator_id = body.operator_id
    if principal.role == "operator":
        if operator_id is not None and operator_id != principal.operator_id:
            raise PermissionDeniedError("an operator key registers vehicles only for its own operator")
        operator_id = principal.operator_id
    if operator_id is None:
        raise DomainError("operator_id", "is required with an admin key")
    params = body.model_dump(include=set(_PARAMETERS), exclude_none=True)
    row = vehicles.create_vehicle(session, id=body.id, operator_id=operator_id, kind=body.kind, **params)
    return VehicleOut.model_validate(row)


@router.get("", summary="List vehicles (an operator key sees its own)")
def list_vehicles(
    principal: PrincipalDep,
    session: SessionDep,
    offset: OffsetQuery = 0,
    limit: LimitQuery = 100,
    operator_id: Annotated[str | None, Query(max_length=64, description="Only this operator's vehicles.")] = None,
    kind: Annotated[Literal["uav", "obstacle"] | None, Query(description="Only this kind.")] = None,
) -> Page[VehicleOut]:
    """A page of live vehicles ordered by id, with the total."""
    if principal.role not in READ_ALL_ROLES:
        if operator_id is not None and operator_id != principal.operator_id:
            raise PermissionDeniedError("an operator key lists only its own vehicles")
        operator_id = principal.operator_id
    rows, total = vehicles.list_vehicles(session, offset=offset, limit=limit, operator_id=operator_id, kind=kind)
    return Page(items=[VehicleOut.model_validate(r) for r in rows], total=total, offset=offset, limit=limit)


@router.get("/{vehicle_id}", summary="One vehicle")
def get_vehicle(vehicle_id: IdPath, principal: PrincipalDep, session: SessionDep) -> VehicleOut:
    """Vehicle ``vehicle_id``; 404 if unknown or deleted."""
    return VehicleOut.model_validate(readable_vehicle(session, principal, vehicle_id))


@router.patch("/{vehicle_id}", summary="Change parameters (its operator, or admin)")
def update_vehicle(
    vehicle_id: IdPath, body: VehicleUpdate, principal: PrincipalDep, session: WriteSessionDep
) -> VehicleOut:
    """Apply the fields given (``null`` clears one); a real change bumps ``version`` and supersedes certificates."""
    writable_vehicle(session, principal, vehicle_id)
    changes = body.model_dump(include=set(_PARAMETERS), exclude_unset=True)
    row = vehicles.update_vehicle(
        session, vehicle_id=vehicle_id, changes=changes, expected_version=body.expected_version
    )
    return VehicleOut.model_validate(row)


@router.post("/{vehicle_id}/transfer", summary="Give a vehicle to another operator (admin)")
def transfer_vehicle(
    vehicle_id: IdPath, body: VehicleTransfer, principal: PrincipalDep, session: WriteSessionDep
) -> VehicleOut:
    """The vehicle now belongs to ``body.operator_id``: ``version`` goes up, its certificates stay in force.

    On the bus its states are accepted on the new operator's keys only (``state/<operator>/<vehicle>``),
    from the monitor's next registry reload; no router rule changes (docs/wire.md, docs/bus.md).
    """
    require_role(principal, "admin")
    row = vehicles.transfer_vehicle(
        session, vehicle_id=vehicle_id, operator_id=body.operator_id, expected_version=body.expected_version
    )
    return VehicleOut.model_validate(row)


@router.delete("/{vehicle_id}", status_code=204, summary="Delete a vehicle (its operator, or admin)")
def delete_vehicle(
    vehicle_id: IdPath,
    principal: PrincipalDep,
    session: WriteSessionDep,
    expected_version: Annotated[
        int | None, Query(ge=1, le=MAX_VERSION, description="Refuse (409) unless at this version.")
    ] = None,
) -> Response:
    """Soft delete: the id is never reused, its history stays, its certificates are superseded."""
    writable_vehicle(session, principal, vehicle_id)
    vehicles.delete_vehicle(session, vehicle_id=vehicle_id, expected_version=expected_version)
    return Response(status_code=204)
