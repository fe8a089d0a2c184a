"""The API on PostgreSQL (``UTM_TEST_POSTGRES_URL``): the same flows, and group commit without the SQLite lock.

Skips without a server, fails in CI (``UTM_REQUIRE_POSTGRES=1``) -- see tests/postgres.py.
"""

from __future__ import annotations

import asyncio
import datetime as dt
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from tests.api.conftest import Api, _build_world
from tests.api.test_certifier import order
from tests.postgres import throwaway_schema
from utm.api import create_app
from utm.api.certifier import GroupCommitCertifier
from utm.registry import certificates, keys, operators
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.settings import Settings

pytestmark = pytest.mark.postgres


@pytest.fixture
def pg_api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Api]:
    with throwaway_schema("api") as url:
        engine = create_engine_for(url)
        try:
            upgrade_to_head(engine)  # a deployment migrates explicitly (`utm db upgrade`); the app does not
            with unit_of_work(session_factory(engine)) as s:
                operators.create_operator(s, id="op-a", name="Operator A")
                operators.create_operator(s, id="op-b", name="Operator B")
                secrets = {}
                for role, op in (("admin", None), ("authority", None), ("auditor", None), ("operator", "op-a")):
                    _, secrets[role] = keys.create_api_key(s, role=role, operator_id=op, label=f"test {role}")
                _, secrets["operator_b"] = keys.create_api_key(
                    s, role="operator", operator_id="op-b", label="test operator b"
                )
        finally:
            engine.dispose()
        settings = Settings(
            data_dir=tmp_path_factory.mktemp("pg"), database_url=url.render_as_string(hide_password=False)
        )
        with TestClient(create_app(settings), raise_server_exceptions=True) as client:
            yield Api(client=client, settings=settings, secrets=secrets)


def test_world_flows_and_group_commit_on_postgres(pg_api: Api) -> None:
    ids = _build_world(pg_api)
    c = pg_api.client
    services = c.app.state.services  # type: ignore[attr-defined]
    assert services.write_lock is None  # PostgreSQL has real concurrent writers
    cert = c.get(f"/v1/certifications/{ids['cert_a1_b1']}", headers=pg_api.auth("operator")).json()
    assert cert["status"] == "valid"
    assert c.get("/v1/vehicles/b1", headers=pg_api.auth("operator")).status_code == 403
    assert c.post("/v1/vehicles", json={"id": "a1", "kind": "uav"}, headers=pg_api.auth("operator")).status_code == 409

    certifier = GroupCommitCertifier(services.sessions, None)

    async def go() -> list[object]:
        orders = [order(("a1", "a2")), order(("a2", "a1")), order(("a1", "ghost")), order(("a1", "a2"))]
        return list(await asyncio.gather(*(certifier.issue(o) for o in orders), return_exceptions=True))

    first, second, ghost, again = asyncio.run(go())
    assert isinstance(ghost, Exception)
    with services.sessions() as s:
        status = {
            r[0].id: certificates.get_certificate(s, certificate_id=r[0].id).status  # type: ignore[index]
            for r in (first, second, again)
        }
    assert list(status.values()) == ["superseded", "valid", "valid"]
    t = dt.datetime.now(dt.UTC).isoformat().replace("+00:00", "Z")
    now = c.get(f"/v1/certifications/in-force?ownship=a1&obstacle=a2&at={t}", headers=pg_api.auth("auditor"))
    assert now.json()["certificate"]["id"] == again[0].id  # type: ignore[index]


def test_fleet_job_on_postgres(pg_api: Api) -> None:
    """The job flow of tests/api/test_certification_jobs.py, with heartbeats and COPY."""
    from tests.api.test_certification_jobs import test_a_fleet_job_is_accepted_at_once_and_certifies_every_pair

    test_a_fleet_job_is_accepted_at_once_and_certifies_every_pair(pg_api)
