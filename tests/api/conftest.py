"""Fixtures for API tests: a real app on a temporary SQLite file, and one key per role.

Migrating takes a while, so one migrated database file is made per session and
copied for each test; every test then starts the real lifespan on its own file.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from utm.api import create_app
from utm.registry import keys, operators
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.settings import Settings


@pytest.fixture(scope="session")
def migrated_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("template") / "utm.sqlite3"
    engine = create_engine_for(f"sqlite:///{path}")
    try:
        upgrade_to_head(engine)
    finally:
        engine.dispose()
    return path


@dataclass
class Api:
    """A started app, its settings, and a bearer secret per role."""

    client: TestClient
    settings: Settings
    secrets: dict[str, str]

    def auth(self, role: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.secrets[role]}"}

    def session(self) -> Session:
        """A fresh session on the same file, to check what is stored (not the app's)."""
        services = self.client.app.state.services  # type: ignore[attr-defined]
        return services.sessions()  # type: ignore[no-any-return]


def _seed(settings: Settings) -> dict[str, str]:
    engine = create_engine_for(settings.resolved_database_url())
    try:
        with unit_of_work(session_factory(engine)) as s:
            operators.create_operator(s, id="op-a", name="Operator A")
            operators.create_operator(s, id="op-b", name="Operator B")
            out = {}
            for role, op in (("admin", None), ("authority", None), ("auditor", None), ("operator", "op-a")):
                _, out[role] = keys.create_api_key(s, role=role, operator_id=op, label=f"test {role}")
            _, out["operator_b"] = keys.create_api_key(s, role="operator", operator_id="op-b", label="test operator b")
            return out
    finally:
        engine.dispose()


@pytest.fixture
def api(tmp_path: Path, migrated_db: Path) -> Iterator[Api]:
    shutil.copy(migrated_db, tmp_path / "utm.sqlite3")
    settings = Settings(data_dir=tmp_path, database_url=None)
    secrets = _seed(settings)
    # Unexpected exceptions propagate out of the client, so a bug cannot hide behind the 500 handler.
    with TestClient(create_app(settings), raise_server_exceptions=True) as client:
        yield Api(client=client, settings=settings, secrets=secrets)
