"""``utm serve`` for real: a uvicorn process on loopback, a key from ``utm keys create``, a clean stop."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import httpx
import pytest

from tests.api.served import UTM, serve_process


@pytest.mark.integration
def test_utm_serve_answers_and_stops_cleanly(tmp_path: Path) -> None:
    env = os.environ | {"UTM_DATA_DIR": str(tmp_path), "UTM_MONITOR_ENABLED": "false", "UTM_BUS_DEV": "1"}
    env.pop("UTM_DATABASE_URL", None)
    secret = subprocess.run(
        [UTM, "keys", "create", "--role", "auditor"], env=env, capture_output=True, text=True, check=True, timeout=60
    ).stdout.strip()
    with serve_process(env, tmp_path / "serve.log") as (base, proc):
        health = httpx.get(f"{base}/healthz", timeout=1)
        assert health.status_code == 200
        body = {
            "ownship": {"r_m": 5, "l": 5, "v_m": 10, "b": 5, "v_b": 6},
            "obstacle": {"r_o": 10, "v_o": 5, "b_o": 2, "v_bo": 5},
            "link": {"T_s": 0.01, "tau_dm": 2, "theta_m": 0.2},
        }
        r = httpx.post(f"{base}/v1/radius", json=body, headers={"Authorization": f"Bearer {secret}"}, timeout=5)
        assert r.status_code == 200, r.text
        assert round(r.json()["r_s"], 2) == 34.00  # Table I case C by formula 2 (the default): n_max = 16
        assert r.json()["held_age"]["n_max"] == 16
        r = httpx.post(
            f"{base}/v1/radius",
            json={**body, "formula": "quan-fu-cai-2022/theorem-2"},
            headers={"Authorization": f"Bearer {secret}"},
            timeout=5,
        )
        assert round(r.json()["r_s"], 2) == 22.31  # Table I case C by the paper's formula
        assert httpx.post(f"{base}/v1/radius", json=body, timeout=5).status_code == 401
    rc = proc.returncode
    assert rc == 0, (tmp_path / "serve.log").read_text()
    assert (tmp_path / "utm.sqlite3").exists()
