"""Operators and keys (admin), the principal cache and revocation."""

from __future__ import annotations

from tests.api.conftest import Api
from utm.api.auth import Principal, PrincipalCache


def test_admin_creates_operator_and_operator_key_that_works(api: Api) -> None:
    c, h = api.client, api.auth("admin")
    assert c.post("/v1/operators", json={"id": "op-c", "name": "C"}, headers=h).status_code == 201
    r = c.post("/v1/keys", json={"role": "operator", "operator_id": "op-c", "label": "c"}, headers=h)
    assert r.status_code == 201, r.text
    created = r.json()
    assert created["secret"].startswith("utm_")
    listed = c.get("/v1/keys", headers=h).json()
    assert created["id"] in {k["id"] for k in listed["items"]}
    assert all("secret" not in k for k in listed["items"])
    mine = {"Authorization": f"Bearer {created['secret']}"}
    r = c.post("/v1/vehicles", json={"id": "c1", "kind": "uav"}, headers=mine)
    assert (r.status_code, r.json()["operator_id"]) == (201, "op-c")
    assert c.get("/v1/operators/op-c", headers=mine).status_code == 200


def test_operator_scope_rules_are_checked(api: Api) -> None:
    h = api.auth("admin")
    assert api.client.post("/v1/keys", json={"role": "operator"}, headers=h).json()["field"] == "operator_id"
    r = api.client.post("/v1/keys", json={"role": "auditor", "operator_id": "op-a"}, headers=h)
    assert r.json()["field"] == "operator_id"
    assert api.client.post("/v1/keys", json={"role": "root"}, headers=h).json()["field"] == "role"


def test_revocation_takes_effect_at_once_in_this_process(api: Api) -> None:
    c, h = api.client, api.auth("admin")
    new = c.post("/v1/keys", json={"role": "auditor"}, headers=h).json()
    theirs = {"Authorization": f"Bearer {new['secret']}"}
    assert c.get("/v1/vehicles", headers=theirs).status_code == 200  # now cached
    r = c.post(f"/v1/keys/{new['id']}/revoke", headers=h)
    assert r.status_code == 200
    assert r.json()["revoked_at"] is not None
    assert c.get("/v1/vehicles", headers=theirs).status_code == 401


def test_cache_entries_expire_after_the_ttl() -> None:
    now = [100.0]
    cache = PrincipalCache(ttl=5.0, clock=lambda: now[0])
    p = Principal(key_id="k", role="auditor", operator_id=None)
    d = cache.digest("utm_secret")
    cache.put(d, p)
    now[0] = 104.9
    assert cache.get(d) is p
    now[0] = 105.0
    assert cache.get(d) is None
    off = PrincipalCache(ttl=0.0)
    off.put(d, p)
    assert off.get(d) is None


def test_key_revoked_elsewhere_stops_within_the_ttl(api: Api) -> None:
    """Another process revokes through the registry: this app honours it once the cache entry expires."""
    import datetime as dt

    from utm.registry import keys
    from utm.registry.db import unit_of_work

    c = api.client
    services = c.app.state.services  # type: ignore[attr-defined]
    now = [0.0]
    services.principals = PrincipalCache(ttl=5.0, clock=lambda: now[0])
    theirs = api.auth("auditor")
    assert c.get("/v1/vehicles", headers=theirs).status_code == 200
    with unit_of_work(services.sessions) as s:
        key_id = keys.authenticate(s, secret=api.secrets["auditor"]).key_id  # type: ignore[union-attr]
        keys.revoke_key(s, key_id=key_id, now=dt.datetime.now(dt.UTC))
    now[0] = 4.9
    assert c.get("/v1/vehicles", headers=theirs).status_code == 200  # still cached: at most the TTL
    now[0] = 5.0
    assert c.get("/v1/vehicles", headers=theirs).status_code == 401
