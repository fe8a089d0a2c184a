"""Bus fixtures: a migrated SQLite registry with two operators, and a simulation bus directory."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy.orm import Session, sessionmaker

from tests.postgres import throwaway_schema
from utm.bus.deployment import BusDir, init_bus
from utm.registry import operators
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head

OPERATORS = ("opA", "opB")


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def registry_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A migrated registry: a SQLite file, and a fresh schema on the test PostgreSQL server."""
    if request.param == "sqlite":
        url = f"sqlite:///{(tmp_path / 'registry.sqlite3').as_posix()}"
        upgrade_to_head(url)
        yield url
        return
    with throwaway_schema("utm_bus") as url:
        upgrade_to_head(url)
        yield url.render_as_string(hide_password=False)


@pytest.fixture
def sqlite_registry_url(tmp_path: Path) -> str:
    """A migrated SQLite registry (for the tests that start processes: once is enough)."""
    url = f"sqlite:///{(tmp_path / 'registry.sqlite3').as_posix()}"
    upgrade_to_head(url)
    return url


@pytest.fixture
def factory(registry_url: str) -> Iterator[sessionmaker[Session]]:
    engine = create_engine_for(registry_url)
    sessions = session_factory(engine)
    with unit_of_work(sessions) as s:
        for op in OPERATORS:
            operators.create_operator(s, id=op, name=f"Operator {op}")
    yield sessions
    engine.dispose()


@pytest.fixture
def bus(tmp_path: Path) -> BusDir:
    return init_bus(tmp_path / "bus", hosts=["127.0.0.1", "localhost"], simulation=True)
