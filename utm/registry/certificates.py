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
import functools
from collections.abc import Callable, Collection
from typing import Any, Literal, cast

from sqlalchemy import ColumnElement, Table, Update, and_, bindparam, inspect, or_, select, update
from sqlalchemy.orm import Session
from sqlalchemy.orm.attributes import set_committed_value

from utm.errors import ConflictError, DomainError, NotFoundError
from utm.registry import changes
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
    "supersede_exact_pairs",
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


def _table() -> Table:
    return cast(Table, Certificate.__table__)


def _supersede_stmt(where: ColumnElement[bool]) -> Update:
    c = _table().c
    # issued_at <= now keeps the interval well-formed if a caller passes an old `now`.
    return (
        update(_table())
        .where(c.status == "valid", c.issued_at <= bindparam("now"), where)
        .values(status="superseded", superseded_at=bindparam("now"), superseded_reason=bindparam("reason"))
    )


@functools.cache
def _supersede_one_pair() -> Update:
    # Built once: for a single certification, building the statement cost more than running it.
    c = _table().c
    return _supersede_stmt(and_(c.ownship_id == bindparam("own"), c.obstacle_id == bindparam("obs")))


def _run_supersede(
    session: Session,
    stmt: Update,
    params: dict[str, Any],
    match: Callable[[Certificate], bool],
    vehicles: Collection[str],
) -> int:
    """Execute a Core UPDATE (no per-row ORM bookkeeping) and mirror it on the certificates the session holds.

    ``vehicles`` (those the statement's certificates may name) go to the change feed if a row changed.
    """
    result = session.execute(stmt, params)
    now = params["now"]
    for obj in list(session.identity_map.values()):
        if not isinstance(obj, Certificate):
            continue
        state = inspect(obj)
        if state.unloaded & {"status", "issued_at", "ownship_id", "obstacle_id"}:
            session.expire(obj)
        elif obj.status == "valid" and obj.issued_at <= now and match(obj):
            set_committed_value(obj, "status", "superseded")
            set_committed_value(obj, "superseded_at", now)
            set_committed_value(obj, "superseded_reason", params["reason"])
    n = int(getattr(result, "rowcount", 0) or 0)
    if n:
        changes.note(session, certificates=vehicles)
    return n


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
    c = _table().c
    conds = []
    if as_ownship:
        conds.append(c.ownship_id == vehicle_id)
    if as_obstacle:
        conds.append(c.obstacle_id == vehicle_id)
    if not conds:
        return 0
    params = {"now": now_utc(now), "reason": reason}

    def match(cert: Certificate) -> bool:
        return (as_ownship and cert.ownship_id == vehicle_id) or (as_obstacle and cert.obstacle_id == vehicle_id)

    return _run_supersede(session, _supersede_stmt(or_(*conds)), params, match, [vehicle_id])


def supersede_exact_pairs(
    session: Session, *, pairs: Collection[tuple[str, str]], now: dt.datetime, reason: str
) -> int:
    """Supersede the valid certificates of exactly these directed ``(ownship, obstacle)`` pairs."""
    if not pairs:
        return 0
    params: dict[str, Any] = {"now": now_utc(now), "reason": reason}
    wanted = list(dict.fromkeys(pairs))
    if len(wanted) == 1:
        ((own, obs),) = wanted
        return _run_supersede(
            session,
            _supersede_one_pair(),
            {**params, "own": own, "obs": obs},
            lambda c: (c.ownship_id, c.obstacle_id) == (own, obs),
            (own, obs),
        )
    # OR of (ownship = ? AND obstacle = ?): SQLite scans the whole table for a row-value IN,
    # but searches the pair index once per term here; chunks keep the expression shallow.
    c = _table().c
    members = set(wanted)  # held rows of later chunks are mirrored early; their statements follow
    done = 0
    for start in range(0, len(wanted), _PAIRS_PER_STATEMENT):
        chunk = wanted[start : start + _PAIRS_PER_STATEMENT]
        cond = or_(*(and_(c.ownship_id == own, c.obstacle_id == obs) for own, obs in chunk))
        done += _run_supersede(
            session,
            _supersede_stmt(cond),
            params,
            lambda cert: (cert.ownship_id, cert.obstacle_id) in members,
            {v for pair in chunk for v in pair},
        )
    return done


_PAIRS_PER_STATEMENT = 100


def supersede_pairs(
    session: Session, *, ownship_ids: Collection[str], obstacle_ids: Collection[str], now: dt.datetime, reason: str
) -> int:
    """Supersede the valid certificates of every pair ownship in ``ownship_ids``, obstacle in ``obstacle_ids``."""
    if not ownship_ids or not obstacle_ids:
        return 0
    c = _table().c
    stmt = _supersede_stmt(and_(c.ownship_id.in_(list(ownship_ids)), c.obstacle_id.in_(list(obstacle_ids))))
    owns, obss = set(ownship_ids), set(obstacle_ids)
    return _run_supersede(
        session,
        stmt,
        {"now": now_utc(now), "reason": reason},
        lambda cert: cert.ownship_id in owns and cert.obstacle_id in obss,
        owns | obss,
    )
