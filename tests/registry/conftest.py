"""Registry fixtures: every test runs on a SQLite file and on PostgreSQL.

PostgreSQL is the test server of :mod:`tests.postgres` (skips without one,
fails in CI).  Each test module gets its own freshly migrated schema, dropped
afterwards; each test starts from empty tables.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from tests.postgres import throwaway_engine
from utm.registry.db import create_engine_for, session_factory, upgrade_to_head
from utm.registry.models import Base
from utm.signing import keyring
from utm.signing.jws import KeyringSigner


@pytest.fixture(scope="module", params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def engine(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Engine]:
    """A migrated registry database (at head) for this test module."""
    if request.param == "sqlite":
        path: Path = tmp_path_factory.mktemp("registry") / "db" / "utm.sqlite3"
        eng = create_engine_for(f"sqlite:///{path}")
        upgrade_to_head(eng)
        yield eng
        eng.dispose()
        return
    with throwaway_engine("utm_test") as eng:
        upgrade_to_head(eng)
        yield eng


@pytest.fixture
def factory(engine: Engine) -> Iterator[sessionmaker[Session]]:
    """Sessions on the module's database; every table is emptied after the test."""
    yield session_factory(engine)
    with engine.begin() as conn:
        for table in reversed(Base.metadata.sorted_tables):
            conn.execute(table.delete())


@pytest.fixture
def backend(engine: Engine) -> str:
    """``sqlite`` or ``postgresql``."""
    return engine.dialect.name


@pytest.fixture
def signer(tmp_path: Path) -> KeyringSigner:
    """A signer on a fresh keyring (one ES256 key), re-reading it at every use."""
    keyring.init(tmp_path / "keys")
    return KeyringSigner(tmp_path / "keys", issuer="urn:utm:test", recheck_s=0.0)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Deselect the SQLite variant of a ``postgres_only`` test (one that needs two concurrent writers).

    Deselected, not skipped: SQLite has one writer at a time, so the test has no SQLite meaning, and CI
    requires that nothing is skipped.
    """
    keep: list[pytest.Item] = []
    dropped: list[pytest.Item] = []
    for item in items:
        callspec = getattr(item, "callspec", None)
        sqlite = callspec is not None and callspec.params.get("engine") == "sqlite"
        (dropped if sqlite and item.get_closest_marker("postgres_only") else keep).append(item)
    if dropped:
        config.hook.pytest_deselected(items=dropped)
        items[:] = keep
