"""Fixtures more than one test package uses."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import Engine

from tests.postgres import throwaway_engine
from utm.registry.db import create_engine_for


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def empty_engine(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Engine]:
    """An unmigrated database (SQLite file, or a fresh PostgreSQL schema), for migration tests."""
    if request.param == "sqlite":
        eng = create_engine_for(f"sqlite:///{tmp_path / 'old.sqlite3'}")
        yield eng
        eng.dispose()
        return
    with throwaway_engine("utm_test") as eng:
        yield eng
