"""Helpers shared by the repositories: time, ids, validation, pagination, conflicts."""

from __future__ import annotations

import datetime as dt
import math
import re
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from sqlalchemy import Select, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from utm.errors import ConflictError, DomainError

__all__ = [
    "MAX_PAGE",
    "check_id",
    "check_number",
    "check_page",
    "conflict_on_integrity",
    "now_utc",
    "paginate",
]

MAX_PAGE = 1000
"""Largest page a list function returns."""

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._:-]{0,63}$")


def now_utc(now: dt.datetime | None = None, *, field: str = "now") -> dt.datetime:
    """``now`` as aware UTC, or the current time; a naive datetime is a :class:`DomainError`."""
    if now is None:
        return dt.datetime.now(dt.UTC)
    if now.tzinfo is None or now.utcoffset() is None:
        raise DomainError(field, "must be timezone-aware")
    return now.astimezone(dt.UTC)


def check_id(field: str, value: str) -> str:
    """A broadcast or operator id: 1-64 characters of ``A-Z a-z 0-9 . _ : -``, starting alphanumeric."""
    if not isinstance(value, str) or not _ID.match(value):
        raise DomainError(field, f"must be 1-64 characters of A-Z a-z 0-9 . _ : - starting alphanumeric, got {value!r}")
    return value


def check_number(field: str, value: Any, *, positive: bool = False, below_one: bool = False) -> float:
    """A finite float ``>= 0`` (``> 0`` if ``positive``; ``< 1`` too if ``below_one``)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DomainError(field, f"must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise DomainError(field, f"must be finite, got {x!r}")
    if positive and x <= 0:
        raise DomainError(field, f"must be > 0, got {x!r}")
    if x < 0:
        raise DomainError(field, f"must be >= 0, got {x!r}")
    if below_one and x >= 1:
        raise DomainError(field, f"must be in [0, 1), got {x!r}")
    return x


def check_page(offset: int, limit: int) -> None:
    """``0 <= offset`` and ``1 <= limit <= MAX_PAGE``."""
    if offset < 0:
        raise DomainError("offset", f"must be >= 0, got {offset}")
    if not 1 <= limit <= MAX_PAGE:
        raise DomainError("limit", f"must be in [1, {MAX_PAGE}], got {limit}")


def paginate(session: Session, stmt: Select[Any], *, offset: int, limit: int) -> tuple[list[Any], int]:
    """One page of ``stmt`` (already ordered) and the total number of rows it selects."""
    check_page(offset, limit)
    total = session.scalar(select(func.count()).select_from(stmt.order_by(None).subquery())) or 0
    rows = list(session.scalars(stmt.offset(offset).limit(limit)))
    return rows, int(total)


@contextmanager
def conflict_on_integrity(session: Session, message: str) -> Iterator[None]:
    """Run a write in a savepoint; an integrity violation undoes it and becomes a :class:`ConflictError`.

    The enclosing transaction stays usable, so the caller's unit of work
    decides whether to roll everything back.
    """
    try:
        with session.begin_nested():
            yield
    except IntegrityError as exc:
        raise ConflictError(message) from exc
