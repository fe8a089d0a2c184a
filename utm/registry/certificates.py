"""Stored certificates: read, list, "in force at t", revoke, supersede.

Certificates are issued by :mod:`utm.registry.certification`.  A row is
never deleted or overwritten; its in-force interval is

    issued_at <= t < min(expires_at, superseded_at, revoked_at)

so a post-flight audit can ask which radius was in force at any time.
Issuing a new certificate for a directed pair supersedes the pair's valid
one at the same instant, so at most one certificate per directed pair is in
force at any t.  Repositories never commit.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Collection
from typing import Literal

from sqlalchemy import and_, or_, select, update
from sqlalchemy.orm import Session

from utm.errors import ConflictError, DomainError, NotFoundError
from utm.registry._common import check_id, now_utc, paginate
from utm.registry.models import CERTIFICATE_STATUSES, Certificate

__all__ = [
    "EffectiveStatus",
    "effective_status",
    "get",
    "get_certificate",
    "in_force_at",
    "list_for_vehicle",
    "revoke",
    "revoke_certificate",
    "supersede_for_vehicle",
    "supersede_pairs",
]

EffectiveStatus = Literal["valid", "expired", "superseded", "revoked"]


def effective_status(cert: Certificate, *, now: dt.datetime | None = None) -> EffectiveStatus:
    """The stored status, with ``valid`` past ``expires_at`` reported as ``expired``."""
    if cert.status == "valid" and now_utc(now) >= cert.expires_at:
        return "expired"
    status: EffectiveStatus = cert.status  # type: ignore[assignment]
    return status


def get_certificate(session: Session, *, certificate_id: str) -> Certificate:
    """The certificate, or :class:`NotFoundError`."""
    row = session.get(Certificate, certificate_id)
    if row is None:
        raise NotFoundError("certificate", certificate_id)
    return row


def list_for_vehicle(
    session: Session,
    *,
    vehicle_id: str,
    as_role: Literal["any", "ownship", "obstacle"] = "any",
    status: str | None = None,
    offset: int = 0,
    limit: int = 100,
) -> tuple[list[Certificate], int]:
    """Certificates naming ``vehicle_id`` (as ownship, obstacle or either), newest first, and the total."""
    if as_role == "ownship":
        cond = Certificate.ownship_id == vehicle_id
    elif as_role == "obstacle":
        cond = Certificate.obstacle_id == vehicle_id
    elif as_role == "any":
        cond = or_(Certificate.ownship_id == vehicle_id, Certificate.obstacle_id == vehicle_id)
    else:
        raise DomainError("as_role", f"must be any, ownship or obstacle, got {as_role!r}")
    stmt = select(Certificate).where(cond)
    if status is not None:
        if status not in CERTIFICATE_STATUSES:
            raise DomainError("status", f"must be one of {', '.join(CERTIFICATE_STATUSES)}, got {status!r}")
        stmt = stmt.where(Certificate.status == status)
    stmt = stmt.order_by(Certificate.issued_at.desc(), Certificate.id)
    return paginate(session, stmt, offset=offset, limit=limit)


def in_force_at(session: Session, *, ownship_id: str, obstacle_id: str, t: dt.datetime) -> Certificate | None:
    """The certificate of the directed pair in force at ``t``, or ``None``.

    In force means ``issued_at <= t < min(expires_at, superseded_at, revoked_at)``
    (absent times count as +infinity).  Should intervals ever overlap, the
    latest issued wins.
    """
    check_id("ownship_id", ownship_id)
    check_id("obstacle_id", obstacle_id)
    t = now_utc(t, field="t")
    stmt = (
        select(Certificate)
        .where(
            Certificate.ownship_id == ownship_id,
            Certificate.obstacle_id == obstacle_id,
            Certificate.issued_at <= t,
            Certificate.expires_at > t,
            or_(Certificate.superseded_at.is_(None), Certificate.superseded_at > t),
            or_(Certificate.revoked_at.is_(None), Certificate.revoked_at > t),
        )
        .order_by(Certificate.issued_at.desc(), Certificate.id.desc())
        .limit(1)
    )
    return session.scalars(stmt).first()


def revoke_certificate(
    session: Session, *, certificate_id: str, reason: str, revoked_by: str, now: dt.datetime | None = None
) -> Certificate:
    """Revoke a valid certificate (expired ones included); :class:`ConflictError` if it is superseded or revoked."""
    if not isinstance(reason, str) or not reason.strip():
        raise DomainError("reason", "a revocation needs a reason")
    t = now_utc(now)
    cert = get_certificate(session, certificate_id=certificate_id)
    if cert.status != "valid":
        raise ConflictError(f"certificate {certificate_id!r} is already {cert.status}")
    if t < cert.issued_at:
        raise DomainError("now", "cannot revoke a certificate before it was issued")
    cert.status = "revoked"
    cert.revoked_at = t
    cert.revoked_reason = reason
    cert.revoked_by = revoked_by
    session.flush()
    return cert


get = get_certificate
"""Alias of :func:`get_certificate`."""
revoke = revoke_certificate
"""Alias of :func:`revoke_certificate`."""


def _supersede(session: Session, where: object, *, now: dt.datetime, reason: str) -> int:
    # issued_at <= now keeps the interval well-formed if a caller passes an old `now`.
    stmt = (
        update(Certificate)
        .where(Certificate.status == "valid", Certificate.issued_at <= now, where)  # type: ignore[arg-type]
        .values(status="superseded", superseded_at=now, superseded_reason=reason)
    )
    return int(session.execute(stmt).rowcount or 0)  # type: ignore[attr-defined]


def supersede_for_vehicle(
    session: Session,
    *,
    vehicle_id: str,
    now: dt.datetime,
    reason: str,
    as_ownship: bool = True,
    as_obstacle: bool = True,
) -> int:
    """Mark every valid certificate that used ``vehicle_id`` as superseded; returns how many."""
    conds = []
    if as_ownship:
        conds.append(Certificate.ownship_id == vehicle_id)
    if as_obstacle:
        conds.append(Certificate.obstacle_id == vehicle_id)
    if not conds:
        return 0
    return _supersede(session, or_(*conds), now=now_utc(now), reason=reason)


def supersede_pairs(
    session: Session, *, ownship_ids: Collection[str], obstacle_ids: Collection[str], now: dt.datetime, reason: str
) -> int:
    """Supersede the valid certificates of every pair ownship in ``ownship_ids``, obstacle in ``obstacle_ids``."""
    if not ownship_ids or not obstacle_ids:
        return 0
    cond = and_(Certificate.ownship_id.in_(list(ownship_ids)), Certificate.obstacle_id.in_(list(obstacle_ids)))
    return _supersede(session, cond, now=now_utc(now), reason=reason)
