"""Engines, sessions, migrations and the unit of work.

Nothing here runs at import: entry points call :func:`create_engine_for`
with ``Settings().resolved_database_url()``, :func:`upgrade_to_head` once at
start-up, and wrap each request or job in :func:`unit_of_work`.

Repositories (the other modules of :mod:`utm.registry`) only ``add`` and
``flush``; the unit of work is the one place that commits or rolls back.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event, make_url
from sqlalchemy.engine import URL
from sqlalchemy.exc import IntegrityError, OperationalError
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.orm.exc import StaleDataError

from utm.errors import ConflictError
from utm.registry import changes

__all__ = [
    "MIGRATIONS_DIR",
    "SQLITE_BUSY_TIMEOUT_MS",
    "alembic_config",
    "create_engine_for",
    "session_factory",
    "unit_of_work",
    "upgrade_to_head",
]

log = logging.getLogger(__name__)

MIGRATIONS_DIR = Path(__file__).with_name("migrations")
"""The Alembic script directory shipped inside the package."""

SQLITE_BUSY_TIMEOUT_MS = 5000
"""How long a SQLite writer waits for another's lock before failing (ms)."""


def _sqlite_file(url: URL) -> Path | None:
    db = url.database
    if not db or db == ":memory:" or db.startswith("file:"):
        return None
    return Path(db)


def create_engine_for(url: str | URL, **kwargs: Any) -> Engine:
    """An engine for ``url`` (SQLite file or PostgreSQL), tuned for the registry.

    SQLite: the parent folder of the file is created; every connection gets
    ``foreign_keys=ON`` (SQLite ignores foreign keys otherwise), WAL journal
    (readers do not block the writer), ``synchronous=NORMAL`` (durable at
    checkpoints, safe with WAL) and a busy timeout.  PostgreSQL: a
    pre-pinged connection pool.  ``kwargs`` go to
    :func:`sqlalchemy.create_engine`.
    """
    u = make_url(url)
    if u.get_backend_name() == "sqlite":
        path = _sqlite_file(u)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        kwargs.setdefault("connect_args", {}).setdefault("timeout", SQLITE_BUSY_TIMEOUT_MS / 1000)
        engine = create_engine(u, **kwargs)
        event.listen(engine, "connect", _sqlite_pragmas)
        # pysqlite's own transaction handling defers BEGIN and breaks SAVEPOINT;
        # emit BEGIN ourselves (the SQLAlchemy-documented recipe).
        event.listen(engine, "begin", lambda conn: conn.exec_driver_sql("BEGIN"))
        return engine
    kwargs.setdefault("pool_pre_ping", True)
    return create_engine(u, **kwargs)


def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
    dbapi_conn.isolation_level = None  # see the "begin" listener above
    cur = dbapi_conn.cursor()
    try:
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    finally:
        cur.close()


def session_factory(engine: Engine) -> sessionmaker[Session]:
    """Sessions bound to ``engine``; objects stay readable after commit; every commit writes the change feed."""
    factory = sessionmaker(bind=engine, expire_on_commit=False, autoflush=True)
    changes.install(factory)
    return factory


def alembic_config(engine_or_url: Engine | str | URL | None = None) -> Config:
    """An Alembic :class:`~alembic.config.Config` for the packaged migrations (no ini file needed)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    if isinstance(engine_or_url, Engine):
        cfg.attributes["engine"] = engine_or_url
    elif engine_or_url is not None:
        cfg.set_main_option("sqlalchemy.url", make_url(engine_or_url).render_as_string(hide_password=False))
    return cfg


def upgrade_to_head(engine_or_url: Engine | str | URL) -> None:
    """Apply every migration up to the newest revision (idempotent)."""
    if isinstance(engine_or_url, Engine):
        engine = engine_or_url
        owned = False
    else:
        engine = create_engine_for(engine_or_url)
        owned = True
    try:
        log.info("migrating %s to head", engine.url.render_as_string(hide_password=True))
        command.upgrade(alembic_config(engine), "head")
    finally:
        if owned:
            engine.dispose()


@contextmanager
def unit_of_work(factory: sessionmaker[Session]) -> Iterator[Session]:
    """A session that commits when the block succeeds and rolls back when it raises.

    Database integrity violations (duplicate id, dangling reference),
    optimistic-version clashes and SQLite's "busy" (a concurrent writer won
    the race) surface as :class:`~utm.errors.ConflictError`; either way
    nothing of the block is written.
    """
    session = factory()
    try:
        try:
            yield session
            session.commit()
        except (IntegrityError, StaleDataError) as exc:
            session.rollback()
            raise ConflictError(conflict_message(exc)) from exc
        except OperationalError as exc:
            session.rollback()
            if _sqlite_busy(exc):
                raise ConflictError("the database is busy with another writer; retry") from exc
            raise
        except BaseException:
            session.rollback()
            raise
    finally:
        session.close()


def _sqlite_busy(exc: OperationalError) -> bool:
    # SQLITE_BUSY (5) and its extended codes, e.g. SQLITE_BUSY_SNAPSHOT when a
    # read-then-write transaction lost the race to another writer under WAL.
    code = getattr(exc.orig, "sqlite_errorcode", None)
    return isinstance(code, int) and code & 0xFF == 5


def conflict_message(exc: IntegrityError | StaleDataError) -> str:
    """A short, driver-independent description of a write conflict."""
    if isinstance(exc, StaleDataError):
        return "the row was changed by someone else; reload and retry"
    orig = str(exc.orig).strip().splitlines()[0] if exc.orig is not None else str(exc)
    return f"write conflicts with stored data: {orig}"
