"""Operators: the organisations that own vehicles.  Repositories never commit."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import select
from sqlalchemy.orm import Session

from utm.errors import ConflictError, DomainError, NotFoundError
from utm.registry._common import check_id, conflict_on_integrity, now_utc, paginate
from utm.registry.models import Operator

__all__ = ["create_operator", "get_operator", "list_operators"]


def create_operator(session: Session, *, id: str, name: str, now: dt.datetime | None = None) -> Operator:
    """Register operator ``id``; :class:`ConflictError` if the id is taken."""
    check_id("id", id)
    if not isinstance(name, str) or not name.strip() or len(name) > 200:
        raise DomainError("name", "must be a non-empty string of at most 200 characters")
    if session.get(Operator, id) is not None:
        raise ConflictError(f"operator {id!r} already exists")
    row = Operator(id=id, name=name, created_at=now_utc(now))
    with conflict_on_integrity(session, f"operator {id!r} already exists"):
        session.add(row)
    return row


def get_operator(session: Session, *, operator_id: str) -> Operator:
    """The operator, or :class:`NotFoundError`."""
    row = session.get(Operator, operator_id)
    if row is None:
        raise NotFoundError("operator", operator_id)
    return row


def list_operators(session: Session, *, offset: int = 0, limit: int = 100) -> tuple[list[Operator], int]:
    """A page of operators ordered by id, and the total count."""
    return paginate(session, select(Operator).order_by(Operator.id), offset=offset, limit=limit)
