"""OAuth 2 JWT access tokens beside API keys: the test signs its own tokens (RSA and EC keys, a JWKS file or URL).

Every check goes through the real app and real routes: 401 for a bad token, 403 for a good token
without a utm role, the role a scope maps to doing what that role may (and not more), and a revoked
subject refused with an unexpired token.
"""

from __future__ import annotations

import json
import shutil
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import jwt
import pytest
from cryptography.hazmat.primitives.asymmetric import rsa
from fastapi.testclient import TestClient
from pydantic import ValidationError

from tests.api.conftest import Api, Template
from tests.api.tokens import AUD, ISS, Issuer, serve_jwks, unsigned
from utm.api import create_app
from utm.api.tokens import looks_like_jwt
from utm.settings import Settings


@pytest.fixture(scope="module")
def issuer() -> Issuer:
    return Issuer.new()


@contextmanager
def _started(template: Template, tmp_path: Path, **jwt_settings: Any) -> Iterator[Api]:
    shutil.copy(template.path, tmp_path / "utm.sqlite3")
    settings = Settings(data_dir=tmp_path, database_url=None, **jwt_settings)
    with TestClient(create_app(settings), raise_server_exceptions=True) as client:
        yield Api(client=client, settings=settings, secrets=template.secrets)


@pytest.fixture
def api_jwt(tmp_path: Path, world_template: Template, issuer: Issuer) -> Iterator[Api]:
    jwks = issuer.write(tmp_path / "jwks.json")
    with _started(world_template, tmp_path, jwt_jwks=str(jwks), jwt_issuer=ISS, jwt_audience=AUD) as api:
        yield api


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


# (scope, claims, method, path, body, status): each role's token does what its role may and is refused the rest.
OPERATOR_A = {"utm_operator": "op-a"}
MAPPED: list[tuple[str, dict[str, Any], str, str, dict[str, Any] | None, int]] = [
    ("utm.admin", {}, "GET", "/v1/keys", None, 200),
    ("utm.admin", {}, "POST", "/v1/operators", {"id": "op-c", "name": "C"}, 201),
    ("utm.authority", {}, "GET", "/v1/keys", None, 403),
    ("utm.authority", {}, "POST", "/v1/certifications/{cert_b}/revoke", {"reason": "t"}, 200),
    ("utm.auditor", {}, "POST", "/v1/certifications/{cert_b}/revoke", {"reason": "t"}, 403),
    ("utm.auditor", {}, "GET", "/v1/vehicles/b1", None, 200),
    ("utm.auditor", {}, "PATCH", "/v1/vehicles/b1", {"v_m": 12.0}, 403),
    ("utm.operator", OPERATOR_A, "POST", "/v1/vehicles", {"id": "a9", "kind": "uav", "operator_id": "op-a"}, 201),
    ("utm.operator", OPERATOR_A, "POST", "/v1/vehicles", {"id": "b9", "kind": "uav", "operator_id": "op-b"}, 403),
    ("utm.operator", OPERATOR_A, "GET", "/v1/vehicles/b1", None, 403),
    ("utm.operator", OPERATOR_A, "GET", "/v1/operators", None, 403),
    ("utm.operator", {"utm_operator": "op-b"}, "GET", "/v1/vehicles/b1", None, 200),
]


@pytest.mark.parametrize("kid", ["rsa-1", "ec-1"])
@pytest.mark.parametrize(
    ("scope", "claims", "method", "path", "body", "status"),
    MAPPED,
    ids=[f"{s} {m} {p} -> {st}" for s, _, m, p, _, st in MAPPED],
)
def test_a_good_token_acts_as_its_scopes_role(
    api_jwt: Api,
    world_template: Template,
    issuer: Issuer,
    kid: str,
    scope: str,
    claims: dict[str, Any],
    method: str,
    path: str,
    body: dict[str, Any] | None,
    status: int,
) -> None:
    token = issuer.token(f"openid {scope} other.scope", kid=kid, **claims)  # other services' scopes are ignored
    assert looks_like_jwt(token)
    r = api_jwt.client.request(method, path.format(**world_template.ids), json=body, headers=bearer(token))
    assert r.status_code == status, r.text


def test_scp_list_and_an_audience_list_are_accepted(api_jwt: Api, issuer: Issuer) -> None:
    token = issuer.token(None, scp=["utm.admin"], aud=["another-service", AUD])
    assert api_jwt.client.get("/v1/keys", headers=bearer(token)).status_code == 200


def _bad_tokens(issuer: Issuer) -> list[tuple[str, str, str]]:
    """(case, token, what the 401's detail says)."""
    now = int(time.time())
    stranger = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    rsa_private = issuer.keys["rsa-1"][0]
    good = {"iss": ISS, "aud": AUD, "sub": "alice", "iat": now, "exp": now + 600, "scope": "utm.admin"}
    return [
        ("expired", issuer.token("utm.admin", iat=now - 900, exp=now - 300), "expired"),
        ("lives over 1 h", issuer.token("utm.admin", lifetime=3600 + 60), "at most 3600 s"),
        ("exp over 1 h from now, no iat", issuer.token("utm.admin", iat=None, lifetime=7200), "more than 3600 s"),
        ("no exp", issuer.token("utm.admin", exp=None), "'exp'"),
        ("wrong aud", issuer.token("utm.admin", aud="another-service"), "audience"),
        ("no aud", issuer.token("utm.admin", aud=None), "'aud'"),
        ("wrong iss", issuer.token("utm.admin", iss="https://evil.example/"), "issuer"),
        ("no sub", issuer.token("utm.admin", sub=None), "'sub'"),
        ("not yet valid", issuer.token("utm.admin", nbf=now + 600), "not valid yet"),
        ("wrong key", issuer.token("utm.admin", signer=stranger), "signature"),
        ("unknown kid", issuer.token("utm.admin", headers={"kid": "nope"}), "kid 'nope'"),
        ("no kid", jwt.encode(good, rsa_private, algorithm="RS256"), "kid"),
        ("alg none", unsigned(good), "'none' is not accepted"),
        ("HS256", jwt.encode(good, "x" * 32, algorithm="HS256"), "'HS256'"),
        ("RS384", jwt.encode(good, rsa_private, algorithm="RS384", headers={"kid": "rsa-1"}), "'RS384'"),
        ("ES256 header on the RSA key", _swap_alg(issuer.token("utm.admin"), "ES256"), "RS256 key"),
        ("tampered payload", _tamper(issuer.token("utm.auditor")), "invalid access token"),
        ("garbage header", "e30x.e30.e30", "invalid access token"),
    ]


def _swap_alg(token: str, alg: str) -> str:
    header = jwt.utils.base64url_encode(f'{{"alg":"{alg}","kid":"rsa-1","typ":"JWT"}}'.encode()).decode()
    return ".".join([header, *token.split(".")[1:]])


def _tamper(token: str) -> str:
    header, _, signature = token.split(".")
    claims = jwt.decode(token, options={"verify_signature": False}) | {"scope": "utm.admin"}
    payload = jwt.utils.base64url_encode(json.dumps(claims).encode()).decode()
    return ".".join([header, payload, signature])


def test_every_bad_token_is_401_with_a_reason_and_changes_nothing(api_jwt: Api, issuer: Issuer) -> None:
    for case, token, reason in _bad_tokens(issuer):
        for method, path, body in (("GET", "/v1/keys", None), ("POST", "/v1/operators", {"id": "op-x", "name": "X"})):
            r = api_jwt.client.request(method, path, json=body, headers=bearer(token))
            assert r.status_code == 401, (case, r.text)
            assert r.headers["content-type"] == "application/problem+json"
            assert r.headers["www-authenticate"] == "Bearer"
            assert reason in r.json()["detail"], (case, r.json()["detail"])
    admin = api_jwt.auth("admin")
    assert api_jwt.client.get("/v1/operators/op-x", headers=admin).status_code == 404
    assert all(k["id"].startswith("key_") for k in api_jwt.client.get("/v1/keys", headers=admin).json()["items"])


@pytest.mark.parametrize(
    ("scope", "claims", "reason"),
    [
        ("openid profile", {}, "grants none"),
        (None, {}, "grants none"),
        ("utm.admin utm.auditor", {}, "grants admin, auditor"),
        ("utm.operator", {}, "'utm_operator' claim"),
        ("utm.operator", {"utm_operator": "bad id/with slash"}, "'utm_operator' claim"),
        ("utm.operator", {"utm_operator": "op-unknown"}, "'op-unknown' is not registered"),
    ],
)
def test_a_good_token_without_exactly_one_utm_role_is_403(
    api_jwt: Api, issuer: Issuer, scope: str | None, claims: dict[str, Any], reason: str
) -> None:
    r = api_jwt.client.get("/v1/formulas", headers=bearer(issuer.token(scope, **claims)))
    assert r.status_code == 403, r.text
    assert r.headers["content-type"] == "application/problem+json" and reason in r.json()["detail"]


def test_a_revoked_subject_is_refused_with_an_unexpired_token(api_jwt: Api, issuer: Issuer) -> None:
    c, admin = api_jwt.client, api_jwt.auth("admin")
    first, second = issuer.token("utm.auditor", sub="carol"), issuer.token("utm.auditor", sub="carol", kid="ec-1")
    assert c.get("/v1/operators", headers=bearer(first)).status_code == 200
    assert c.get("/v1/operators", headers=bearer(second)).status_code == 200
    [ident] = [k for k in c.get("/v1/keys", headers=admin).json()["items"] if k["id"].startswith("tok_")]
    assert ident["role"] == "auditor" and "sub=carol" in ident["label"] and ident["revoked_at"] is None
    # One identity for every token of the subject (the id per-identity limits key on), whatever key signed it.
    assert c.get(f"/v1/keys/{ident['id']}", headers=admin).json()["label"] == ident["label"]
    assert c.post(f"/v1/keys/{ident['id']}/revoke", headers=admin).status_code == 200
    for token in (first, second, issuer.token("utm.admin", sub="carol")):
        r = c.get("/v1/operators", headers=bearer(token))
        assert r.status_code == 401 and "revoked" in r.json()["detail"], r.text
    assert c.get("/v1/operators", headers=bearer(issuer.token("utm.auditor", sub="dave"))).status_code == 200


def test_an_operator_subject_follows_its_latest_token(api_jwt: Api, issuer: Issuer) -> None:
    c, admin = api_jwt.client, api_jwt.auth("admin")
    assert c.get("/v1/vehicles/b1", headers=bearer(issuer.token("utm.auditor", sub="erin"))).status_code == 200
    as_op = bearer(issuer.token("utm.operator", sub="erin", utm_operator="op-a"))
    assert c.get("/v1/vehicles/b1", headers=as_op).status_code == 403
    [ident] = [k for k in c.get("/v1/keys", headers=admin).json()["items"] if "sub=erin" in k["label"]]
    assert (ident["role"], ident["operator_id"]) == ("operator", "op-a")


def test_tokens_are_refused_when_no_jwks_is_configured(api: Api, issuer: Issuer) -> None:
    r = api.client.get("/v1/formulas", headers=bearer(issuer.token("utm.admin")))
    assert r.status_code == 401 and "API keys only" in r.json()["detail"]
    assert api.client.get("/v1/formulas", headers=api.auth("auditor")).status_code == 200  # keys still work


def test_api_keys_still_work_beside_tokens(api_jwt: Api) -> None:
    assert api_jwt.client.get("/v1/keys", headers=api_jwt.auth("admin")).status_code == 200
    assert api_jwt.client.get("/v1/keys", headers=bearer("utm_not-a-key")).status_code == 401


def test_a_replaced_jwks_file_is_read_again(tmp_path: Path, world_template: Template) -> None:
    old, new = Issuer.new(), Issuer.new()
    path = old.write(tmp_path / "jwks.json")
    with _started(world_template, tmp_path, jwt_jwks=str(path), jwt_issuer=ISS, jwt_audience=AUD) as api:
        assert api.client.get("/v1/formulas", headers=bearer(old.token(sub="k1"))).status_code == 200
        new.write(path)  # rotation: the old keys are gone
        r = api.client.get("/v1/formulas", headers=bearer(old.token(sub="k2")))
        assert r.status_code == 401 and "signature" in r.json()["detail"]
        assert api.client.get("/v1/formulas", headers=bearer(new.token(sub="k3"))).status_code == 200
        path.write_text("{not json")  # a broken file refuses every token (fails closed) ...
        r = api.client.get("/v1/formulas", headers=bearer(new.token(sub="k4")))
        assert r.status_code == 401 and "unusable" in r.json()["detail"]
        assert api.client.get("/v1/formulas", headers=api.auth("auditor")).status_code == 200  # ... not keys


def test_a_jwks_url_is_fetched_once_and_cached(tmp_path: Path, world_template: Template, issuer: Issuer) -> None:
    with (
        serve_jwks(issuer) as (url, fetches),
        _started(world_template, tmp_path, jwt_jwks=url, jwt_issuer=ISS, jwt_audience=AUD) as api,
    ):
        for sub, kid in (("u1", "rsa-1"), ("u2", "ec-1"), ("u3", "rsa-1")):
            r = api.client.get("/v1/formulas", headers=bearer(issuer.token("utm.auditor", sub=sub, kid=kid)))
            assert r.status_code == 200, r.text
        assert len(fetches) == 1
        r = api.client.get("/v1/formulas", headers=bearer(issuer.token("utm.auditor", headers={"kid": "gone"})))
        assert r.status_code == 401 and "kid 'gone'" in r.json()["detail"]


def test_an_unreachable_jwks_url_is_401_not_500(tmp_path: Path, world_template: Template, issuer: Issuer) -> None:
    with serve_jwks(issuer) as (url, _):
        pass  # the server is gone: its port refuses connections
    settings = {"jwt_jwks": url, "jwt_issuer": ISS, "jwt_audience": AUD, "jwt_jwks_timeout_s": 2.0}
    with _started(world_template, tmp_path, **settings) as api:
        r = api.client.get("/v1/formulas", headers=bearer(issuer.token()))
        assert r.status_code == 401 and "cannot be fetched" in r.json()["detail"]


@pytest.mark.parametrize(
    "values",
    [
        {"jwt_jwks": "jwks.json"},  # no issuer, no audience
        {"jwt_jwks": "jwks.json", "jwt_issuer": ISS},
        {"jwt_jwks": "jwks.json", "jwt_issuer": ISS, "jwt_audience": AUD, "jwt_max_lifetime_s": 7200},
    ],
)
def test_token_settings_are_validated(tmp_path: Path, values: dict[str, Any]) -> None:
    with pytest.raises(ValidationError):
        Settings(data_dir=tmp_path, **values)


def test_a_plain_http_jwks_url_off_loopback_is_refused(tmp_path: Path) -> None:
    from utm.api.tokens import verifier_from_settings

    settings = Settings(data_dir=tmp_path, jwt_jwks="http://auth.example/jwks", jwt_issuer=ISS, jwt_audience=AUD)
    with pytest.raises(ValueError, match="https"):
        verifier_from_settings(settings)


def test_a_jwks_url_that_never_answers_is_a_bounded_401(
    tmp_path: Path, world_template: Template, issuer: Issuer
) -> None:
    with socket.socket() as silent:  # accepts connections (the kernel's backlog) and never says a word
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        url = f"http://127.0.0.1:{silent.getsockname()[1]}/jwks.json"
        settings = {"jwt_jwks": url, "jwt_issuer": ISS, "jwt_audience": AUD, "jwt_jwks_timeout_s": 1.0}
        with _started(world_template, tmp_path, **settings) as api:
            r = api.client.get("/v1/formulas", headers=bearer(issuer.token()))
            assert r.status_code == 401 and "cannot be fetched" in r.json()["detail"]
            assert api.client.get("/v1/formulas", headers=api.auth("auditor")).status_code == 200


def test_a_failing_jwks_url_is_not_fetched_for_every_token(
    tmp_path: Path, world_template: Template, issuer: Issuer
) -> None:
    with (
        serve_jwks(issuer, status=503) as (url, fetches),
        _started(world_template, tmp_path, jwt_jwks=url, jwt_issuer=ISS, jwt_audience=AUD) as api,
    ):
        for sub in ("f1", "f2", "f3"):
            r = api.client.get("/v1/formulas", headers=bearer(issuer.token(sub=sub)))
            assert r.status_code == 401 and "cannot be fetched" in r.json()["detail"]
        assert len(fetches) == 1  # refused without fetching again for UTM_JWT_JWKS_CACHE_S / 10
