"""Fixtures for API tests: a real app on a temporary SQLite file, and one key per role.

Migrating takes a while, so one migrated database file is made per session and
copied for each test; every test then starts the real lifespan on its own file.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from utm.api import create_app
from utm.registry import keys, operators
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.settings import Settings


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
        upgrade_to_head(engine)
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


@dataclass(frozen=True)
class Template:
    """A database file made once per session, copied for each test that starts from it."""

    path: Path
    secrets: dict[str, str]
    ids: dict[str, str]


@contextmanager
def _started(template: Template, tmp_path: Path) -> Iterator[Api]:
    shutil.copy(template.path, tmp_path / "utm.sqlite3")
    keys = template.path.parent / "signing"  # the keys that signed the template's certificates go with them
    if keys.is_dir():
        shutil.copytree(keys, tmp_path / "signing")
    settings = Settings(data_dir=tmp_path, database_url=None)
    # Unexpected exceptions propagate out of the client, so a bug cannot hide behind the 500 handler.
    with TestClient(create_app(settings), raise_server_exceptions=True) as client:
        yield Api(client=client, settings=settings, secrets=template.secrets)


@pytest.fixture(scope="session")
def seeded(tmp_path_factory: pytest.TempPathFactory) -> Template:
    """Two operators (op-a, op-b) and one key per role; ``operator`` is op-a's, ``operator_b`` op-b's."""
    folder = tmp_path_factory.mktemp("seeded")
    secrets = _seed(Settings(data_dir=folder, database_url=None))
    return Template(path=folder / "utm.sqlite3", secrets=secrets, ids={})


@pytest.fixture
def api(tmp_path: Path, seeded: Template) -> Iterator[Api]:
    with _started(seeded, tmp_path) as api:
        yield api


UAV_A = {"r_m": 5.0, "l": 5.0, "v_m": 10.0, "b": 3.0, "v_b": 3.0}
LINK_B = {"T_s": 0.01, "tau_dm": 1.0, "theta_m": 0.1, "b_o": 1.0, "v_bo": 1.0}


@dataclass
class World:
    """Stored data every authorisation test needs: vehicles of two operators, links, certificates."""

    api: Api
    ids: dict[str, str]


def _build_world(api: Api) -> dict[str, str]:
    c = api.client
    for vid, who, kind, params in (
        ("a1", "operator", "uav", UAV_A),
        ("a2", "operator", "uav", UAV_A),
        ("b1", "operator_b", "uav", UAV_A),
        ("balloon", "operator_b", "obstacle", {"r_o": 10.0, "v_o": 5.0}),
    ):
        r = c.post("/v1/vehicles", json={"id": vid, "kind": kind, **params}, headers=api.auth(who))
        assert r.status_code == 201, r.text
        r = c.post(f"/v1/vehicles/{vid}/links", json=LINK_B, headers=api.auth(who))
        assert r.status_code == 201, r.text
    ids = {"op_b": "op-b", "b1": "b1", "job": "no-such-job"}
    r = c.post("/v1/certifications", json={"ownship_id": "a1", "obstacle_id": "b1"}, headers=api.auth("authority"))
    assert r.status_code == 201, r.text
    ids["cert_a1_b1"] = r.json()["certificates"][0]["id"]
    r = c.post("/v1/certifications", json={"ownship_id": "b1", "obstacle_id": "balloon"}, headers=api.auth("authority"))
    assert r.status_code == 201, r.text
    ids["cert_b"] = r.json()["certificates"][0]["id"]
    r = c.get("/v1/keys", headers=api.auth("admin"))
    ids["key_operator_b"] = next(k["id"] for k in r.json()["items"] if k["label"] == "test operator b")
    return ids


@pytest.fixture(scope="session")
def world_template(seeded: Template, tmp_path_factory: pytest.TempPathFactory) -> Template:
    """op-a flies uav a1 and a2; op-b flies uav b1 and the balloon; every link declared;
    certificates a1 <- b1 and b1 <- balloon.  Built once through the API itself."""
    folder = tmp_path_factory.mktemp("world")
    with _started(seeded, folder) as api:
        ids = _build_world(api)
    return Template(path=folder / "utm.sqlite3", secrets=seeded.secrets, ids=ids)


@pytest.fixture
def world(tmp_path: Path, world_template: Template) -> Iterator[World]:
    with _started(world_template, tmp_path) as api:
        yield World(api=api, ids=dict(world_template.ids))
