"""schemathesis 4 with every check against the served OpenAPI document: no server error, no undocumented status.

The service runs in a real uvicorn on loopback (the embedded app, default limits, a fresh registry with
one admin key); the schemathesis CLI runs in another process against ``/openapi.json`` with that key,
every check (``--checks all``, listed in the config so that it can make per-operation exceptions), a
fixed seed, deterministic generation and a bounded number of examples per operation, so the run is the
same each time and takes about a minute.  ``tests/api/schemathesis.toml`` says which answers are
expected where JSON Schema cannot state a rule.  The longer run of docs/api.md is
``UTM_SCHEMATHESIS_EXAMPLES=500 pytest tests/api/test_schemathesis.py``.

``POST /v1/keys/{key_id}/revoke`` is left out: the run would revoke its own key (found through
``GET /v1/keys``) and get 401 for the rest; its errors are tested in tests/api/test_keys.py.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.api.served import serving
from utm.api.service import build_service_app
from utm.registry import keys
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.settings import Settings

pytestmark = [pytest.mark.integration, pytest.mark.slow]

CONFIG = Path(__file__).with_name("schemathesis.toml")
SCHEMATHESIS = Path(sys.executable).with_name("schemathesis")


def _admin_secret(settings: Settings) -> str:
    engine = create_engine_for(settings.resolved_database_url())
    try:
        upgrade_to_head(engine)
        with unit_of_work(session_factory(engine)) as session:
            _, secret = keys.create_api_key(session, role="admin", operator_id=None, label="schemathesis")
    finally:
        engine.dispose()
    return secret


def test_schemathesis_finds_no_server_error_and_no_undocumented_status(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    examples = int(os.environ.get("UTM_SCHEMATHESIS_EXAMPLES", "15"))
    for name, value in {"UTM_MONITOR_ENABLED": "false", "UTM_AUDIT_ENABLED": "false"}.items():
        monkeypatch.setenv(name, value)  # the API alone; the monitor's and recorder's routes are not built
    settings = Settings(data_dir=tmp_path / "data", database_url=None)
    settings.data_dir.mkdir()
    secret = _admin_secret(settings)
    report = tmp_path / "junit.xml"
    with serving(build_service_app(settings)) as base:
        cmd = [
            str(SCHEMATHESIS),
            "--config-file",
            str(CONFIG),
            "run",
            f"{base}/openapi.json",
            "--exclude-path",
            "/v1/keys/{key_id}/revoke",
            "--header",
            f"Authorization: Bearer {secret}",
            "--max-examples",
            str(examples),
            "--seed",
            "13",
            "--generation-deterministic",
            "--workers",
            "2",
            "--request-timeout",
            "30",
            "--report",
            "junit",
            "--report-junit-path",
            str(report),
        ]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=tmp_path, check=False)
    out = done.stdout + done.stderr
    assert done.returncode == 0, out[-20_000:]
    assert "unique failure" not in out, out[-20_000:]
    assert report.exists()
