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
    # the shared router/ certificate is recorded too (revocable like any other), before the service's
    assert [(r["role"], r["state"]) for r in rows] == [
        ("router", "in force"),
        ("service", "in force"),
        ("operator", "in force"),
    ]
    code, out, _ = utm("acl", str(bus))
    acl = json.loads(out)
    assert {"id": "operator.acme", "cert_common_names": [cn]} in acl["subjects"]

    code, out, err = utm("revoke", cn)
    assert code == 0 and f"revoked {cn}" in out, err
    code, _, err = utm("revoke", cn)
    assert code == 2 and "already revoked" in err
    code, out, _ = utm("list", "--json")
    assert json.loads(out.splitlines()[2])["state"].startswith("revoked")
    code, out, _ = utm("acl", str(bus))
    assert cn not in out
    code, _, err = utm("acl", str(tmp_path / "nowhere"))
    assert code == 2 and "not a bus directory" in err


def test_router_credentials_each_router_its_own_all_in_the_mesh_subject(
    tmp_path: Path, sqlite_registry_url: str
) -> None:
    runner = CliRunner()
    bus = tmp_path / "bus"

    def utm(*args: str) -> tuple[int, str, str]:
        r = runner.invoke(app, ["bus", *args, "--registry", sqlite_registry_url])
        return r.exit_code, r.stdout, r.stderr

    def mesh() -> list[str]:
        code, out, err = utm("acl", str(bus))
        assert code == 0, err
        return next((s["cert_common_names"] for s in json.loads(out)["subjects"] if s["id"] == "router"), [])

    assert utm("init", str(bus), "--host", "127.0.0.1")[0] == 0
    shared = json.loads((bus / "router" / "credential.json").read_text())["common_name"]
    assert mesh() == [shared]
    code, _, err = utm("issue", str(bus), "--role", "router")
    assert code == 2 and "host" in err  # a router's certificate names its host
    code, _, err = utm("issue", str(bus), "--role", "service", "--host", "x.example")
    assert code == 2 and "client certificate only" in err
    made = []
    for host in ("router-1.example", "router-2.example"):
        code, out, err = utm("issue", str(bus), "--role", "router", "--host", host, "--host", "10.0.0.5")
        assert code == 0, err
        made.append(json.loads((Path(out.strip()) / "credential.json").read_text())["common_name"])
    assert made[0] != made[1] and all(cn.startswith("router.") for cn in made)
    assert mesh() == sorted([shared, *made])
    assert utm("revoke", made[0])[0] == 0
    assert mesh() == sorted([shared, made[1]])
    assert utm("revoke", shared)[0] == 0
    assert mesh() == [made[1]]

    service = next((bus / "credentials").glob("service.*"))
    r = runner.invoke(
        app, ["router", "--bus", str(bus), "--registry", sqlite_registry_url, "--credential", str(service)]
    )
    assert r.exit_code == 2 and "not a router's" in r.stderr, r.output
    revoked = bus / "credentials" / made[0]
    r = runner.invoke(
        app, ["router", "--bus", str(bus), "--registry", sqlite_registry_url, "--credential", str(revoked)]
    )
    assert r.exit_code == 2 and "not in force" in r.stderr, r.output
