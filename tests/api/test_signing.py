"""The API serves what a verifier needs: each certificate's JWS, the JWK Set, the signed revocation list."""

from __future__ import annotations

import datetime as dt

from tests.api.conftest import World
from utm.signing import read_revocation_list, verify_certificate
from utm.signing.keyring import KEYRING_FILE


def test_issued_certificates_carry_a_jws_served_byte_identical_with_the_certificates_access_rules(
    world: World,
) -> None:
    api, ids = world.api, world.ids
    c = api.client
    r = c.post(
        "/v1/certifications",
        json={"ownship_id": "a1", "obstacle_id": "a2", "both_directions": True},
        headers=api.auth("authority"),
    )
    assert r.status_code == 201, r.text
    issued = r.json()["certificates"]
    jwks = c.get("/.well-known/jwks.json")  # no key needed
    assert jwks.status_code == 200 and jwks.headers["cache-control"] == "public, max-age=300"
    now = dt.datetime.now(dt.UTC)
    for cert in issued:
        got = c.get(f"/v1/certifications/{cert['id']}/jws", headers=api.auth("operator"))
        assert got.status_code == 200 and got.headers["content-type"] == "application/jwt"
        assert got.text == cert["jws"]
        assert c.get(f"/v1/certifications/{cert['id']}", headers=api.auth("auditor")).json()["jws"] == cert["jws"]
        assert verify_certificate(got.text, jwks.json(), at=now).valid
    # b1 <- balloon concerns op-b only: op-a's key may not read its JWS, nobody may without a key
    other = ids["cert_b"]
    assert c.get(f"/v1/certifications/{other}/jws", headers=api.auth("operator")).status_code == 403
    assert c.get(f"/v1/certifications/{other}/jws").status_code == 401
    assert c.get(f"/v1/certifications/{other}/jws", headers=api.auth("operator_b")).status_code == 200
    missing = c.get("/v1/certifications/nope/jws", headers=api.auth("admin"))
    assert missing.status_code == 404 and missing.headers["content-type"] == "application/problem+json"


def test_fleet_certification_signs_every_pair(world: World) -> None:
    api = world.api
    c = api.client
    r = c.post(
        "/v1/certifications/fleet", json={"vehicle_ids": ["a1", "a2", "b1", "balloon"]}, headers=api.auth("authority")
    )
    assert r.status_code == 201, r.text
    jwks = c.get("/.well-known/jwks.json").json()
    page = c.get(
        "/v1/certifications",
        params={"vehicle_id": "a1", "as_role": "ownship", "status": "valid"},
        headers=api.auth("admin"),
    ).json()
    assert page["total"] == 3
    now = dt.datetime.now(dt.UTC)
    assert all(verify_certificate(item["jws"], jwks, at=now).valid for item in page["items"])


def test_the_revocation_list_is_public_signed_and_names_a_revoked_certificate(world: World) -> None:
    api, ids = world.api, world.ids
    c = api.client
    cert = ids["cert_a1_b1"]
    r = c.post(f"/v1/certifications/{cert}/revoke", json={"reason": "test"}, headers=api.auth("authority"))
    assert r.status_code == 200, r.text
    listing = c.get("/v1/certifications/revoked")
    assert listing.status_code == 200 and listing.headers["content-type"] == "application/jwt"
    assert listing.headers["cache-control"] == "no-cache"
    jwks = c.get("/.well-known/jwks.json").json()
    rl = read_revocation_list(listing.text, jwks)
    assert set(rl.revoked) == {cert} and rl.expires_at - rl.issued_at == dt.timedelta(hours=1)
    jws = c.get(f"/v1/certifications/{cert}/jws", headers=api.auth("admin")).text
    v = verify_certificate(jws, jwks, at=dt.datetime.now(dt.UTC), revocations=rl)
    assert not v.valid and (v.reason or "").startswith("revoked at")


def test_the_service_made_its_own_keyring_under_the_data_dir(world: World) -> None:
    d = world.api.settings.data_dir / "signing"
    assert (d / KEYRING_FILE).exists() and oct((d / KEYRING_FILE).stat().st_mode & 0o777) == "0o600"
    (key,) = world.api.client.get("/.well-known/jwks.json").json()["keys"]
    assert key["alg"] == "ES256" and key["crv"] == "P-256" and "d" not in key
