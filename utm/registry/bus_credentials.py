"""Bus credentials: the registry's record of the client certificates :mod:`utm.bus` issued.  Never commits.

A row holds a certificate's public facts (serial, common name, role,
operator, validity) and its revocation.  :func:`in_force` is what the
router's access control is generated from: neither revoked nor outside its
validity window at ``now``.
"""

from __future__ import annotations

import datetime as dt

from sqlalchemy import or_, select
from sqlalchemy.orm import Session

from utm.errors import ConflictError, DomainError, NotFoundError
from utm.registry._common import check_id, conflict_on_integrity, now_utc
from utm.registry.models import BUS_ROLES, BusCredential, Operator

__all__ = [
    "OPERATOR_ROLES",
    "check_bus_role",
    "find_credential",
    "in_force",
    "list_credentials",
    "record_credential",
    "revoke_credential",
]

OPERATOR_ROLES = ("operator", "dashboard", "simulator")
"""Roles that act for exactly one operator; the others act for none."""


def check_bus_role(role: str, operator_id: str | None) -> None:
    """A known role, with an operator exactly when the role acts for one; :class:`DomainError` otherwise."""
    if role not in BUS_ROLES:
        raise DomainError("role", f"must be one of {', '.join(BUS_ROLES)}, got {role!r}")
    if role in OPERATOR_ROLES and operator_id is None:
        raise DomainError("operator", f"a {role} credential must name its operator")
    if role not in OPERATOR_ROLES and operator_id is not None:
        raise DomainError("operator", f"a {role} credential acts for no operator")
    if operator_id is not None:
        check_id("operator", operator_id)


def record_credential(
    session: Session,
    *,
    serial: str,
    common_name: str,
    role: str,
    operator_id: str | None,
    not_before: dt.datetime,
    not_after: dt.datetime,
    label: str = "",
    now: dt.datetime | None = None,
) -> BusCredential:
    """Record an issued certificate; the operator must exist; a reused serial or name is a conflict."""
    check_bus_role(role, operator_id)
    if operator_id is not None and session.get(Operator, operator_id) is None:
        raise NotFoundError("operator", operator_id)
    if not isinstance(label, str) or len(label) > 200:
        raise DomainError("label", "must be a string of at most 200 characters")
    if not_after <= not_before:
        raise DomainError("not_after", "must be after not_before")
    row = BusCredential(
        serial=serial,
        common_name=common_name,
        role=role,
        operator_id=operator_id,
        label=label,
        not_before=now_utc(not_before, field="not_before"),
        not_after=now_utc(not_after, field="not_after"),
        issued_at=now_utc(now),
    )
    with conflict_on_integrity(session, f"a bus credential with serial {serial} or name {common_name} exists"):
        session.add(row)
    return row


def find_credential(session: Session, ident: str) -> BusCredential:
    """The credential whose serial or common name is ``ident``, or :class:`NotFoundError`."""
    row = (
        session.get(BusCredential, ident.lower())
        or session.scalars(select(BusCredential).where(BusCredential.common_name == ident)).first()
    )
    if row is None:
        raise NotFoundError("bus credential", ident)
    return row


def revoke_credential(session: Session, ident: str, *, now: dt.datetime | None = None) -> BusCredential:
    """Revoke a credential (by serial or common name) from ``now`` on; a second revocation is a conflict."""
    row = find_credential(session, ident)
    if row.revoked_at is not None:
        raise ConflictError(f"bus credential {row.common_name} is already revoked")
    row.revoked_at = now_utc(now)
    session.flush()
    return row


def list_credentials(session: Session) -> list[BusCredential]:
    """Every credential ever issued, oldest first."""
    return list(session.scalars(select(BusCredential).order_by(BusCredential.issued_at, BusCredential.serial)))


def in_force(session: Session, *, now: dt.datetime | None = None) -> list[BusCredential]:
    """Credentials neither revoked (as of ``now``) nor outside their validity window, by common name.

    A credential whose operator no longer exists in the registry is left out.
    """
    t = now_utc(now)
    stmt = (
        select(BusCredential)
        .outerjoin(Operator, Operator.id == BusCredential.operator_id)
        .where(
            or_(BusCredential.revoked_at.is_(None), BusCredential.revoked_at > t),
            BusCredential.not_before <= t,
            BusCredential.not_after > t,
            or_(BusCredential.operator_id.is_(None), Operator.id.is_not(None)),
        )
        .order_by(BusCredential.common_name)
    )
    return list(session.scalars(stmt))
