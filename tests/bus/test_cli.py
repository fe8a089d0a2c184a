"""``utm bus``: init, issue, list, revoke, acl, through the command line (typer's runner, a real SQLite file)."""

from __future__ import annotations

import json
import stat
from pathlib import Path

from typer.testing import CliRunner

from utm.cli.main import app
from utm.registry import operators
from utm.registry.db import create_engine_for, session_factory, unit_of_work


def test_init_issue_list_revoke_acl(tmp_path: Path, sqlite_registry_url: str) -> None:
    runner = CliRunner()
    url = sqlite_registry_url
    bus = tmp_path / "bus"

    def utm(*args: str) -> tuple[int, str, str]:
        r = runner.invoke(app, ["bus", *args, "--registry", url])
        return r.exit_code, r.stdout, r.stderr

    code, out, err = utm("init", str(bus), "--host", "127.0.0.1")
    assert code == 0, err
    assert "service credential service." in out
    code, _, err = utm("init", str(bus), "--host", "127.0.0.1")
    assert code == 2 and "already holds a bus" in err
    code, _, err = utm("issue", str(bus), "--operator", "acme")
    assert code == 2 and "operator 'acme' not found" in err  # nothing issued for an unknown operator
    engine = create_engine_for(url)
    with unit_of_work(session_factory(engine)) as s:
        operators.create_operator(s, id="acme", name="Acme")
    engine.dispose()
    code, out, err = utm("issue", str(bus), "--operator", "acme", "--days", "1", "--out", str(tmp_path / "acme"))
    assert code == 0, err
    assert Path(out.strip()) == tmp_path / "acme"
    assert stat.S_IMODE((tmp_path / "acme" / "key.pem").stat().st_mode) == 0o600
    cn = json.loads((tmp_path / "acme" / "credential.json").read_text())["common_name"]
    assert cn.startswith("op.acme.")
    code, _, err = utm("issue", str(bus), "--role", "simulator", "--operator", "acme")
    assert code == 2 and "not a simulation deployment" in err

    code, out, _ = utm("list", "--json")
    rows = [json.loads(line) for line in out.splitlines()]
    assert [(r["role"], r["state"]) for r in rows] == [("service", "in force"), ("operator", "in force")]
    code, out, _ = utm("acl", str(bus))
    acl = json.loads(out)
    assert {"id": "operator.acme", "cert_common_names": [cn]} in acl["subjects"]

    code, out, err = utm("revoke", cn)
    assert code == 0 and f"revoked {cn}" in out, err
    code, _, err = utm("revoke", cn)
    assert code == 2 and "already revoked" in err
    code, out, _ = utm("list", "--json")
    assert json.loads(out.splitlines()[1])["state"].startswith("revoked")
    code, out, _ = utm("acl", str(bus))
    assert cn not in out
    code, _, err = utm("acl", str(tmp_path / "nowhere"))
    assert code == 2 and "not a bus directory" in err
