"""Registry fixtures: every test runs on a SQLite file and on PostgreSQL.

PostgreSQL comes from ``UTM_TEST_POSTGRES_URL`` (``.ci/run`` starts a
private server and sets it).  Without it the PostgreSQL variants skip with a
reason, unless ``UTM_REQUIRE_POSTGRES=1`` (CI), where they fail.  Each test
module gets its own freshly migrated schema, dropped afterwards; each test
starts from empty tables.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import Engine, create_engine, make_url, text
from sqlalchemy.orm import Session, sessionmaker

from utm.registry.db import create_engine_for, session_factory, upgrade_to_head
from utm.registry.models import Base

PG_URL_ENV = "UTM_TEST_POSTGRES_URL"
PG_REQUIRED_ENV = "UTM_REQUIRE_POSTGRES"


def postgres_base_url() -> str:
    """The test server's URL, or skip / fail as the environment says."""
    url = os.environ.get(PG_URL_ENV)
    if url:
        return url
    if os.environ.get(PG_REQUIRED_ENV) == "1":
        pytest.fail(f"{PG_REQUIRED_ENV}=1 but {PG_URL_ENV} is not set: the PostgreSQL tests must run here")
    pytest.skip(f"PostgreSQL variant: set {PG_URL_ENV} (e.g. postgresql+psycopg://postgres@127.0.0.1:5432/utm_test)")


def _postgres_schema_engine(base_url: str, schema: str) -> tuple[Engine, Engine]:
    admin = create_engine(base_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    url = make_url(base_url).update_query_dict({"options": f"-csearch_path={schema}"})
    return admin, create_engine_for(url)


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
    base = postgres_base_url()
    schema = f"utm_test_{uuid.uuid4().hex[:12]}"
    admin, eng = _postgres_schema_engine(base, schema)
    try:
        upgrade_to_head(eng)
        yield eng
    finally:
        eng.dispose()
        with admin.connect() as conn:
            conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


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
