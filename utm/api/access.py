"""Ownership checks shared by routes: which vehicles and certificates a caller may read or change.

They load the row through the registry (404 for an unknown id) and then
decide (403), so an operator key is refused someone else's vehicle whatever
the endpoint.
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from utm.api.auth import READ_ALL_ROLES, Principal
from utm.errors import PermissionDeniedError
from utm.registry import vehicles
from utm.registry.models import Certificate, Vehicle

__all__ = ["readable_certificate", "readable_vehicle", "writable_vehicle"]


def readable_vehicle(
    session: Session, principal: Principal, vehicle_id: str, *, include_deleted: bool = False
) -> Vehicle:
    """The vehicle, if ``principal`` may read it (its own operator's, or a read-all role)."""
    row = vehicles.get_vehicle(session, vehicle_id=vehicle_id, include_deleted=include_deleted)
    if not principal.can_read_operator(row.operator_id):
        raise PermissionDeniedError(f"vehicle {vehicle_id!r} belongs to another operator")
    return row


def writable_vehicle(session: Session, principal: Principal, vehicle_id: str) -> Vehicle:
    """The vehicle, if ``principal`` may change it and its link declarations (its operator, or admin)."""
    row = vehicles.get_vehicle(session, vehicle_id=vehicle_id)
    if not principal.can_manage_operator(row.operator_id):
        if principal.role == "operator":
            raise PermissionDeniedError(f"vehicle {vehicle_id!r} belongs to another operator")
        raise PermissionDeniedError(f"role {principal.role!r} may not change vehicles")
    return row


def readable_certificate(session: Session, principal: Principal, cert: Certificate) -> Certificate:
    """``cert``, if ``principal`` may read it: read-all roles, or the operator of either vehicle of the pair."""
    if principal.role in READ_ALL_ROLES:
        return cert
    for vid in (cert.ownship_id, cert.obstacle_id):
        v = vehicles.get_vehicle(session, vehicle_id=vid, include_deleted=True)
        if principal.can_read_operator(v.operator_id):
            return cert
    raise PermissionDeniedError(f"certificate {cert.id!r} concerns no vehicle of this operator")
