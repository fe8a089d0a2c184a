"""``utm certificates verify`` and ``utm signing`` as subprocesses, against a real ``utm serve`` on loopback.

Issue over REST, fetch the JWS, verify offline with the JWK Set fetched from the server's URL and from a
file; revoke; rotate while the service runs (new certificates get the new kid, old ones still verify);
retire (old ones fail with the reason); exit codes 0, 1 and 2.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from tests.api.conftest import LINK_B, UAV_A
from tests.api.served import UTM, serve_process
from tests.signing.helpers import claims_of


@dataclass
class Served:
    base: str
    env: dict[str, str]
    auth: dict[str, str]
    keys_dir: Path


@pytest.fixture
def served(tmp_path: Path) -> Iterator[Served]:
    env = os.environ | {
        "UTM_DATA_DIR": str(tmp_path),
        "UTM_MONITOR_ENABLED": "false",
        "UTM_AUDIT_ENABLED": "false",
        "UTM_BUS_DEV": "1",  # a local test run: no secured bus needed for the API
    }
    for name in ("UTM_DATABASE_URL", "UTM_SIGNING_KEYS_DIR", "UTM_SIGNING_ISSUER"):
        env.pop(name, None)
    secret = subprocess.run(
        [UTM, "keys", "create", "--role", "admin"], env=env, capture_output=True, text=True, check=True, timeout=60
    ).stdout.strip()
    with serve_process(env, tmp_path / "serve.log") as (base, _):
        yield Served(base, env, {"Authorization": f"Bearer {secret}"}, tmp_path / "signing")


def _utm(served: Served, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([UTM, *args], env=served.env, capture_output=True, text=True, timeout=60)


def _setup(s: Served) -> None:
    r = httpx.post(f"{s.base}/v1/operators", json={"id": "op1", "name": "Op"}, headers=s.auth, timeout=5)
    assert r.status_code == 201, r.text
    for vid in ("u1", "u2"):
        body = {"id": vid, "kind": "uav", "operator_id": "op1", **UAV_A}
        assert httpx.post(f"{s.base}/v1/vehicles", json=body, headers=s.auth, timeout=5).status_code == 201
        r = httpx.post(f"{s.base}/v1/vehicles/{vid}/links", json=LINK_B, headers=s.auth, timeout=5)
        assert r.status_code == 201, r.text


def _certify(s: Served, own: str, obs: str, tmp: Path) -> tuple[str, Path]:
    r = httpx.post(
        f"{s.base}/v1/certifications", json={"ownship_id": own, "obstacle_id": obs}, headers=s.auth, timeout=10
    )
    assert r.status_code == 201, r.text
    cid = r.json()["certificates"][0]["id"]
    jws = httpx.get(f"{s.base}/v1/certifications/{cid}/jws", headers=s.auth, timeout=5).text
    path = tmp / f"{cid}.jwt"
    path.write_text(jws)
    return cid, path


@pytest.mark.integration
@pytest.mark.slow
def test_verify_offline_revoke_rotate_retire(served: Served, tmp_path: Path) -> None:
    s = served
    _setup(s)
    jwks_url = f"{s.base}/.well-known/jwks.json"
    rl_url = f"{s.base}/v1/certifications/revoked"
    cid, cert = _certify(s, "u1", "u2", tmp_path)

    ok = _utm(s, "certificates", "verify", str(cert), "--jwks", jwks_url, "--revocations", rl_url)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert ok.stdout.strip().endswith("VALID") and "recomputes from the inputs" in ok.stdout

    # offline: the JWK Set and the revocation list as files, the certificate as the API's JSON
    jwks_file = tmp_path / "jwks.json"
    jwks_file.write_text(httpx.get(jwks_url, timeout=5).text)
    as_json = tmp_path / "cert.json"
    as_json.write_text(httpx.get(f"{s.base}/v1/certifications/{cid}", headers=s.auth, timeout=5).text)
    r = _utm(s, "certificates", "verify", str(as_json), "--jwks", str(jwks_file), "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["valid"] is True
    exp = claims_of(cert.read_text())["exp"]
    r = _utm(s, "certificates", "verify", str(cert), "--jwks", str(jwks_file), "--at", f"@{exp}")
    assert r.returncode == 2 and "not an ISO 8601 time" in r.stderr
    r = _utm(s, "certificates", "verify", str(cert), "--jwks", str(jwks_file), "--at", "2099-01-01T00:00:00Z")
    assert r.returncode == 1 and "INVALID: expired at" in r.stdout

    # usage errors: exit 2
    r = _utm(s, "certificates", "verify", str(cert), "--jwks", str(tmp_path / "none.json"))
    assert r.returncode == 2 and "cannot read the JWK Set" in r.stderr
    assert _utm(s, "certificates", "verify", str(cert), "--jwks", str(jwks_file), "--at", "2026-01-01").returncode == 2

    # rotate while the service runs: the next certificate carries the new kid; the old one still verifies
    old_kid = json.loads(_b64(cert.read_text().split(".")[0]))["kid"]
    r = _utm(s, "signing", "rotate")
    assert r.returncode == 0, r.stderr
    new_kid = r.stdout.split()[2].rstrip(";")
    _published(jwks_url, new_kid, True)  # the service re-reads the keyring within a second
    _, cert2 = _certify(s, "u2", "u1", tmp_path)
    header = json.loads(_b64(cert2.read_text().split(".")[0]))
    assert header["kid"] == new_kid != old_kid
    for c in (cert, cert2):
        r = _utm(s, "certificates", "verify", str(c), "--jwks", jwks_url, "--revocations", rl_url)
        assert r.returncode == 0, r.stdout

    # revoke the first: it fails with the revocation time
    r = httpx.post(f"{s.base}/v1/certifications/{cid}/revoke", json={"reason": "test"}, headers=s.auth, timeout=5)
    assert r.status_code == 200
    r = _utm(s, "certificates", "verify", str(cert), "--jwks", jwks_url, "--revocations", rl_url)
    assert r.returncode == 1 and "INVALID: revoked at" in r.stdout

    # the old key cannot retire while its certificate is within its validity; --force retires it anyway
    r = _utm(s, "signing", "retire", "--", old_kid)  # a thumbprint kid may start with "-"
    assert r.returncode == 1 and "stays" in r.stdout
    assert _utm(s, "signing", "retire", "--force", "--", old_kid).returncode == 0
    listed = _utm(s, "signing", "list").stdout
    assert f"{old_kid}\tES256\tretired" in listed and f"{new_kid}\tES256\tcurrent" in listed
    _published(jwks_url, old_kid, False)
    r = _utm(s, "certificates", "verify", str(cert), "--jwks", jwks_url, "--revocations", rl_url)
    assert r.returncode == 1 and f"signed by key {old_kid}, which is retired" in r.stdout
    r = _utm(s, "certificates", "verify", str(cert2), "--jwks", jwks_url, "--revocations", rl_url)
    assert r.returncode == 0, r.stdout


def _published(jwks_url: str, kid: str, wanted: bool) -> None:
    deadline = time.monotonic() + 10
    while (kid in {k["kid"] for k in httpx.get(jwks_url, timeout=5).json()["keys"]}) != wanted:
        assert time.monotonic() < deadline, f"the service did not pick up the keyring change of {kid}"
        time.sleep(0.1)


def _b64(seg: str) -> bytes:
    import base64

    return base64.urlsafe_b64decode(seg + "=" * (-len(seg) % 4))


@pytest.mark.integration
def test_backfill_then_verify_with_the_printed_jwks_and_the_local_keyring(tmp_path: Path) -> None:
    from tests.signing.helpers import registry
    from utm.registry.certification import certify_pair
    from utm.registry.db import unit_of_work

    factory = registry(tmp_path)  # <tmp>/utm.sqlite3, the default of UTM_DATA_DIR=<tmp>
    now = dt.datetime.now(dt.UTC)
    with unit_of_work(factory) as s:
        cid = certify_pair(
            s, ownship_id="a", obstacle_id="balloon", issued_by="k", validity=dt.timedelta(hours=1), now=now
        ).id
    env = os.environ | {"UTM_DATA_DIR": str(tmp_path)}
    for name in ("UTM_DATABASE_URL", "UTM_SIGNING_KEYS_DIR", "UTM_SIGNING_ISSUER"):
        env.pop(name, None)
    served = Served("", env, {}, tmp_path / "signing")
    assert _utm(served, "signing", "init").returncode == 0
    r = _utm(served, "signing", "backfill")
    assert r.returncode == 0 and "signed 1 certificate(s)" in r.stdout, r.stderr
    with factory() as s:
        from utm.registry import certificates

        jws = certificates.get_certificate(s, certificate_id=cid).jws
    assert jws is not None
    (tmp_path / "cert.jwt").write_text(jws)
    jwks = _utm(served, "signing", "jwks")
    (tmp_path / "jwks.json").write_text(jwks.stdout)
    r = _utm(served, "certificates", "verify", str(tmp_path / "cert.jwt"), "--jwks", str(tmp_path / "jwks.json"))
    assert r.returncode == 0 and "revocation  not checked" in r.stdout, r.stdout
    r = _utm(served, "certificates", "verify", "-", "--json")  # stdin, and the local keyring's keys
    assert r.returncode == 2 and "empty" in r.stderr  # nothing on stdin
    r = subprocess.run(
        [UTM, "certificates", "verify", "-", "--json"], input=jws, env=env, capture_output=True, text=True, timeout=60
    )
    out = json.loads(r.stdout)
    assert r.returncode == 0 and out["valid"] and out["jwks"].startswith("the local keyring")
