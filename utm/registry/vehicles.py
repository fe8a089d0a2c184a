"""Vehicles: cooperative UAVs and non-cooperative obstacles.  Repositories never commit.

Every change of a vehicle's parameters bumps its ``version`` and supersedes
each valid certificate that used the vehicle, as ownship or as obstacle;
the old certificates stay readable (status ``superseded``).

Deletion is soft: the row gets ``deleted_at``, disappears from
:func:`get_vehicle` and :func:`list_vehicles`, its certificates are
superseded, and its id is never reused (certificates and audit trails keep
pointing at it; a broadcast id that came back with other parameters would
make the history ambiguous).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from utm.errors import ConflictError, DomainError, NotFoundError
from utm.registry._common import check_id, check_number, conflict_on_integrity, now_utc, paginate
from utm.registry.certificates import supersede_for_vehicle
from utm.registry.models import OBSTACLE_FIELDS, UAV_FIELDS, VEHICLE_KINDS, Operator, Vehicle

__all__ = [
    "PARAMETERS",
    "create_vehicle",
    "delete_vehicle",
    "get_vehicle",
    "list_vehicles",
    "transfer_vehicle",
    "update_vehicle",
]

PARAMETERS: dict[str, tuple[str, ...]] = {"uav": UAV_FIELDS, "obstacle": OBSTACLE_FIELDS}
"""The parameters each kind of vehicle has."""


def _check_kind(kind: str) -> str:
    if kind not in VEHICLE_KINDS:
        raise DomainError("kind", f"must be one of {', '.join(VEHICLE_KINDS)}, got {kind!r}")
    return kind


def _check_params(kind: str, params: Mapping[str, Any]) -> dict[str, float | None]:
    """Validate parameter values for ``kind``; ``None`` means "not yet known"."""
    allowed = PARAMETERS[kind]
    out: dict[str, float | None] = {}
    for name, value in params.items():
        if name not in allowed:
            raise DomainError(name, f"is not a parameter of a {kind} (those are {', '.join(allowed)})")
        out[name] = None if value is None else check_number(name, value, positive=name == "l")
    return out


def create_vehicle(
    session: Session,
    *,
    id: str,
    operator_id: str,
    kind: str,
    now: dt.datetime | None = None,
    provisional_basis: str | None = None,
    **params: float | None,
) -> Vehicle:
    """Register a vehicle with version 1.

    ``params`` are the kind's parameters (``uav``: ``r_m, l, v_m, b, v_b``;
    ``obstacle``: ``r_o, v_o``), SI units; missing ones stay NULL until
    updated.  ``provisional_basis`` registers an obstacle *provisionally*,
    saying from what the service derived its parameters
    (:mod:`utm.registry.provisional`).  :class:`ConflictError` if the id exists or existed (ids of
    deleted vehicles are not reused); :class:`NotFoundError` for an unknown
    operator; :class:`DomainError` for a bad value, naming the field.
    """
    check_id("id", id)
    _check_kind(kind)
    values = _check_params(kind, params)
    if session.get(Operator, operator_id) is None:
        raise NotFoundError("operator", operator_id)
    existing = session.get(Vehicle, id)
    if existing is not None:
        what = "was deleted; vehicle ids are not reused" if existing.deleted_at else "already exists"
        raise ConflictError(f"vehicle {id!r} {what}")
    if provisional_basis is not None and kind != "obstacle":
        raise DomainError("kind", "only an obstacle can be registered provisionally")
    t = now_utc(now)
    row = Vehicle(
        id=id,
        operator_id=operator_id,
        kind=kind,
        created_at=t,
        updated_at=t,
        provisional=provisional_basis is not None,
        provisional_basis=provisional_basis,
        **values,
    )
    with conflict_on_integrity(session, f"vehicle {id!r} already exists"):
        session.add(row)
    return row


def get_vehicle(session: Session, *, vehicle_id: str, include_deleted: bool = False) -> Vehicle:
    """The vehicle, or :class:`NotFoundError` (also for a deleted one unless ``include_deleted``)."""
    row = session.get(Vehicle, vehicle_id)
    if row is None or (row.deleted_at is not None and not include_deleted):
        raise NotFoundError("vehicle", vehicle_id)
    return row


def list_vehicles(
    session: Session,
    *,
    offset: int = 0,
    limit: int = 100,
    operator_id: str | None = None,
    kind: str | None = None,
) -> tuple[list[Vehicle], int]:
    """A page of live vehicles ordered by id, and the total count, optionally for one operator or kind."""
    stmt = select(Vehicle).where(Vehicle.deleted_at.is_(None))
    if operator_id is not None:
        stmt = stmt.where(Vehicle.operator_id == operator_id)
    if kind is not None:
        stmt = stmt.where(Vehicle.kind == _check_kind(kind))
    return paginate(session, stmt.order_by(Vehicle.id), offset=offset, limit=limit)


def _check_version(row: Vehicle, expected_version: int | None) -> None:
    if expected_version is not None and row.version != expected_version:
        raise ConflictError(f"vehicle {row.id!r} is at version {row.version}, not {expected_version}")


def update_vehicle(
    session: Session,
    *,
    vehicle_id: str,
    changes: Mapping[str, float | None],
    expected_version: int | None = None,
    now: dt.datetime | None = None,
) -> Vehicle:
    """Change some parameters of a vehicle (``None`` clears one).

    If anything actually changes, ``version`` goes up by one, ``updated_at``
    is ``now`` and every valid certificate that used the vehicle is
    superseded; an update that changes nothing writes nothing.
    ``expected_version`` (optimistic concurrency, e.g. from ``If-Match``)
    gives :class:`ConflictError` when it is not the stored version.  The
    kind and the operator are not parameters and cannot change here.
    """
    row = get_vehicle(session, vehicle_id=vehicle_id)
    _check_version(row, expected_version)
    values = _check_params(row.kind, changes)
    changed = {k: v for k, v in values.items() if getattr(row, k) != v}
    if not changed:
        return row
    t = now_utc(now)
    for name, value in changed.items():
        setattr(row, name, value)
    row.updated_at = t
    session.flush()  # the version counter goes up here
    supersede_for_vehicle(
        session, vehicle_id=row.id, now=t, reason=f"vehicle {row.id} changed to version {row.version}"
    )
    return row


def transfer_vehicle(
    session: Session,
    *,
    vehicle_id: str,
    operator_id: str,
    expected_version: int | None = None,
    now: dt.datetime | None = None,
) -> Vehicle:
    """Give a vehicle to another operator; ``version`` goes up by one, a transfer to its own operator writes nothing.

    No certified number depends on the operator, so its certificates stay in force.  The owner's
    bus keys are ``state/<operator>/<vehicle>`` (``docs/wire.md``): the monitor accepts the vehicle's
    states on the new operator's keys only, from its next registry reload, and no router rule changes.
    :class:`NotFoundError` for an unknown vehicle or operator, :class:`ConflictError` for a stale version.
    """
    row = get_vehicle(session, vehicle_id=vehicle_id)
    _check_version(row, expected_version)
    if session.get(Operator, operator_id) is None:
        raise NotFoundError("operator", operator_id)
    if row.operator_id == operator_id:
        return row
    row.operator_id = operator_id
    row.updated_at = now_utc(now)
    session.flush()  # the version counter goes up here
    return row


def delete_vehicle(
    session: Session, *, vehicle_id: str, expected_version: int | None = None, now: dt.datetime | None = None
) -> Vehicle:
    """Soft-delete a vehicle and supersede its valid certificates; the row and its history stay."""
    row = get_vehicle(session, vehicle_id=vehicle_id)
    _check_version(row, expected_version)
    t = now_utc(now)
    row.deleted_at = t
    row.updated_at = t
    session.flush()
    supersede_for_vehicle(session, vehicle_id=row.id, now=t, reason=f"vehicle {row.id} deleted")
    return row


def count_vehicles(session: Session) -> int:
    """How many live vehicles the registry holds."""
    return int(session.scalar(select(func.count()).select_from(Vehicle).where(Vehicle.deleted_at.is_(None))) or 0)
