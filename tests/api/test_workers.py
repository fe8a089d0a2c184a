"""``utm serve --workers N``: what the workers cannot share is refused up front; on PostgreSQL, two workers
serve one port, a key revoked through either stops working in both within the principal cache's TTL, and
an identity's rate limit is one count in a shared Redis, whichever worker answers."""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.api.served import UTM, serve_process
from tests.api.stores import rate_limit_store
from tests.postgres import throwaway_schema
from utm.api.auth import PRINCIPAL_CACHE_TTL_S
from utm.registry import keys
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head

BODY = {
    "ownship": {"r_m": 5, "l": 5, "v_m": 10, "b": 5, "v_b": 6},
    "obstacle": {"r_o": 10, "v_o": 5, "b_o": 2, "v_bo": 5},
    "link": {"T_s": 0.01, "tau_dm": 2, "theta_m": 0.2},
}


def _env(tmp_path: Path, **more: str) -> dict[str, str]:
    env = dict(os.environ)
    for name in ("UTM_DATABASE_URL", "UTM_RATE_LIMIT", "UTM_MONITOR_ENABLED", "UTM_AUDIT_ENABLED"):
        env.pop(name, None)
    env.pop("UTM_RATE_LIMIT_STORAGE", None)
    return env | {"UTM_DATA_DIR": str(tmp_path), "UTM_BUS_DEV": "1", **more}


def test_workers_refuse_what_they_cannot_share(tmp_path: Path) -> None:
    out = subprocess.run(
        [UTM, "serve", "--workers", "2", "--port", "0"],
        env=_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2, out.stderr
    for reason in ("must be PostgreSQL", "UTM_RATE_LIMIT_STORAGE", "UTM_MONITOR_ENABLED", "UTM_AUDIT_ENABLED"):
        assert reason in out.stderr
    assert not (tmp_path / "utm.sqlite3").exists()  # refused before anything was made


@pytest.fixture
def pg_url() -> Iterator[tuple[str, dict[str, str]]]:
    """A migrated schema of the test server with an admin and an auditor key: its URL and the secrets."""
    with throwaway_schema("workers") as url:
        engine = create_engine_for(url)
        try:
            upgrade_to_head(engine)
            with unit_of_work(session_factory(engine)) as s:
                secrets = {role: keys.create_api_key(s, role=role, label=role)[1] for role in ("admin", "auditor")}
        finally:
            engine.dispose()
        yield url.render_as_string(hide_password=False), secrets


def _workers_of(pid: int) -> list[int]:
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    return [int(c) for c in children if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]


def _radius_status(base: str, secret: str) -> int:
    # a new connection each time, so the kernel hands it to either worker
    with httpx.Client(base_url=base, timeout=10) as c:
        return c.post("/v1/radius", json=BODY, headers={"Authorization": f"Bearer {secret}"}).status_code


@pytest.mark.postgres
@pytest.mark.integration
def test_two_workers_share_a_revocation_and_a_rate_limit(tmp_path: Path, pg_url: tuple[str, dict[str, str]]) -> None:
    url, secrets = pg_url
    with rate_limit_store("redis") as store:
        env = _env(
            tmp_path,
            UTM_DATABASE_URL=url,
            UTM_RATE_LIMIT=f"{LIMIT}/hour",
            UTM_RATE_LIMIT_STORAGE=store,
            UTM_MONITOR_ENABLED="false",
            UTM_AUDIT_ENABLED="false",
        )
        _serve_two_workers(tmp_path, env, secrets)


LIMIT = 30
"""Requests per identity per hour in the workers' test: the auditor's 24 fit; the admin's 3 and 27 more do."""


def _serve_two_workers(tmp_path: Path, env: dict[str, str], secrets: dict[str, str]) -> None:
    with serve_process(env, tmp_path / "serve.log", timeout=120, args=["--workers", "2"]) as (base, proc):
        assert len(_workers_of(proc.pid)) == 2
        # every worker sees the key (and caches it); 24 connections reach both but for 2^-23
        assert [_radius_status(base, secrets["auditor"]) for _ in range(24)] == [200] * 24
        with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {secrets['admin']}"}) as c:
            items = c.get("/v1/keys").json()["items"]
            key_id = next(k["id"] for k in items if k["label"] == "auditor")
            assert c.post(f"/v1/keys/{key_id}/revoke").status_code == 200
        revoked = time.monotonic()
        # the other worker still holds the key for at most its TTL; after it, no connection gets through
        while time.monotonic() < revoked + PRINCIPAL_CACHE_TTL_S + 0.5:
            time.sleep(0.1)
        assert [_radius_status(base, secrets["auditor"]) for _ in range(24)] == [401] * 24
        assert _radius_status(base, secrets["admin"]) == 200  # the admin's third request (a 401 counts for no one)
        # one count in the shared store: counted by each worker alone, the admin would get up to twice the limit
        statuses = [_radius_status(base, secrets["admin"]) for _ in range(LIMIT)]
        assert statuses == [200] * (LIMIT - 3) + [429] * 3, statuses
    assert proc.returncode == 0, (tmp_path / "serve.log").read_text()
