"""The registry's change feed: which vehicles changed, and whose certificates, since a version.

Monitors hold the registry in memory and refresh it every few seconds; at a million
certificates a full reload is the most expensive thing they do.  Every transaction that
changes what a monitor reads appends rows to ``registry_changes``, one per vehicle and
kind of change, and a monitor asks for the rows after the last version it applied
(:func:`since`):

- ``vehicle``: the vehicle's row (parameters, operator, deletion) or its declared link changed;
- ``certificates``: a certificate naming the vehicle (as ownship or obstacle) was issued,
  superseded or revoked.

The rows are collected while the transaction runs -- ORM changes by a ``before_flush``
hook, Core statements (supersede, bulk insert) by :func:`note` -- and written just before
the commit.  On PostgreSQL that write takes a transaction-level advisory lock, so the
versions (a sequence) are handed out in commit order: a reader that has seen version
``v`` has seen every committed change up to ``v`` (without it, a long transaction that
took a lower version could commit after a reader moved past it).  The lock is held from
the log insert to the commit only, not through the transaction.  SQLite has one writer
at a time anyway.  :func:`install` puts the hooks on a session factory
(:func:`utm.registry.db.session_factory` does it for every factory).

Writes that bypass the sessions (SQL by hand) are not in the feed; readers also reload in
full now and then (:class:`utm.monitor.registry_source.SqlRegistry`).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable
from dataclasses import dataclass
from itertools import chain
from typing import Any

from sqlalchemy import event, func, insert, select, text
from sqlalchemy.orm import Session, sessionmaker

from utm.registry.models import CHANGE_KINDS, Certificate, LinkStatistics, RegistryChange, Vehicle

__all__ = ["ADVISORY_LOCK_KEY", "ChangeSet", "head", "install", "note", "since"]

ADVISORY_LOCK_KEY = 0x75746D_0001
"""PostgreSQL advisory lock that orders the feed's writers (``pg_advisory_xact_lock``)."""

_PENDING = "utm.registry.changes"


def note(session: Session, *, vehicles: Iterable[str] = (), certificates: Iterable[str] = ()) -> None:
    """Record that these vehicles changed, or certificates naming them did, in the session's transaction."""
    pending: set[tuple[str, str]] = session.info.setdefault(_PENDING, set())
    pending.update((str(v), "vehicle") for v in vehicles)
    pending.update((str(v), "certificates") for v in certificates)


def _collect(session: Session, _flush_context: Any, _instances: Any) -> None:
    vehicles: set[str] = set()
    certs: set[str] = set()
    for obj in chain(session.new, session.dirty, session.deleted):
        if isinstance(obj, Vehicle):
            vehicles.add(obj.id)
        elif isinstance(obj, LinkStatistics) and obj.origin == "declared":
            vehicles.add(obj.vehicle_id)
        elif isinstance(obj, Certificate):
            certs.update((obj.ownship_id, obj.obstacle_id))
    if vehicles or certs:
        note(session, vehicles=vehicles, certificates=certs)


def _write(session: Session) -> None:
    if session.in_nested_transaction():
        return  # a savepoint: the outer transaction writes the feed when it commits
    session.flush()  # so that the before_flush hook has seen every ORM change
    pending: set[tuple[str, str]] | None = session.info.pop(_PENDING, None)
    if not pending:
        return
    conn = session.connection()
    if conn.dialect.name == "postgresql":
        conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": ADVISORY_LOCK_KEY})
    at = dt.datetime.now(dt.UTC)
    conn.execute(
        insert(RegistryChange),
        [{"vehicle_id": v, "kind": k, "at": at} for v, k in sorted(pending, key=lambda p: (p[1], p[0]))],
    )


def _forget(session: Session, *_: Any) -> None:
    session.info.pop(_PENDING, None)


def install(factory: sessionmaker[Session]) -> None:
    """Write the change feed from every session of ``factory`` (idempotent)."""
    if event.contains(factory, "before_flush", _collect):
        return
    event.listen(factory, "before_flush", _collect)
    event.listen(factory, "before_commit", _write)
    event.listen(factory, "after_rollback", _forget)


def head(session: Session) -> int:
    """The newest version of the feed (0 while it is empty)."""
    return int(session.scalar(select(func.max(RegistryChange.version))) or 0)


@dataclass(frozen=True)
class ChangeSet:
    """Changes after a version: up to ``version`` (the newest applied), by kind."""

    version: int
    vehicles: frozenset[str]
    certificates: frozenset[str]

    @property
    def empty(self) -> bool:
        return not self.vehicles and not self.certificates


def since(session: Session, version: int, *, limit: int = 10_000) -> ChangeSet | None:
    """The changes after ``version``; ``None`` if there are more than ``limit`` rows (reload in full instead)."""
    rows = session.execute(
        select(RegistryChange.version, RegistryChange.vehicle_id, RegistryChange.kind)
        .where(RegistryChange.version > version)
        .order_by(RegistryChange.version)
        .limit(limit + 1)
    ).all()
    if len(rows) > limit:
        return None
    by_kind: dict[str, set[str]] = {k: set() for k in CHANGE_KINDS}
    for _, vid, kind in rows:
        by_kind.setdefault(kind, set()).add(vid)
    return ChangeSet(
        version=max((int(r[0]) for r in rows), default=version),
        vehicles=frozenset(by_kind["vehicle"]),
        certificates=frozenset(by_kind["certificates"]),
    )
