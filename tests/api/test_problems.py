"""Errors come back as RFC 9457 problem+json, name the field, and leave the registry unchanged."""

from __future__ import annotations

import json
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.api.conftest import Api, World
from tests.api.test_auth_table import RADIUS, _snapshot


def _problem(r: Any, status: int) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    body: dict[str, Any] = r.json()
    assert body["status"] == status
    assert body["type"].startswith("urn:utm:problem:")
    assert body["title"] and body["detail"]
    return body


@pytest.mark.parametrize(
    ("section", "field", "value"),
    [
        ("link", "theta_m", 1.0),
        ("link", "theta_m", -0.1),
        ("link", "T_s", 0.0),
        ("ownship", "l", -5),
        ("ownship", "b", -1),
        ("obstacle", "v_bo", "1"),  # a string is not a number
        ("obstacle", "r_o", None),
        ("ownship", "v_m", True),
    ],
)
def test_radius_validation_names_the_field(api: Api, section: str, field: str, value: Any) -> None:
    body = json.loads(json.dumps(RADIUS))
    body[section][field] = value
    r = api.client.post("/v1/radius", json=body, headers=api.auth("auditor"))
    problem = _problem(r, 422)
    assert problem["field"] == f"{section}.{field}"
    assert problem["errors"][0]["loc"] == ["body", section, field]


def test_unknown_and_missing_fields_are_refused(api: Api) -> None:
    body = json.loads(json.dumps(RADIUS))
    body["link"]["tau_d"] = body["link"].pop("tau_dm")  # a typo must not silently mean tau_dm = 0
    problem = _problem(api.client.post("/v1/radius", json=body, headers=api.auth("auditor")), 422)
    assert {e["field"] for e in problem["errors"]} == {"link.tau_dm", "link.tau_d"}


def test_nan_and_infinity_are_refused(api: Api) -> None:
    text = json.dumps(RADIUS).replace('"tau_dm": 1', '"tau_dm": NaN')
    r = api.client.post("/v1/radius", content=text, headers=api.auth("auditor") | {"content-type": "application/json"})
    assert _problem(r, 422)["field"] == "link.tau_dm"
    text = json.dumps(RADIUS).replace('"v_m": 10', '"v_m": Infinity')
    r = api.client.post("/v1/radius", content=text, headers=api.auth("auditor") | {"content-type": "application/json"})
    assert _problem(r, 422)["field"] == "ownship.v_m"


@pytest.mark.parametrize(
    ("path", "section", "field"),
    [
        ("/v1/radius", "ownship", "v_m"),
        ("/v1/radius", "ownship", "r_m"),  # answered "ownship" (issue 13)
        ("/v1/radius", "link", "tau_dm"),  # answered "r_e" (issue 13)
        ("/v1/radius/inverse", "link", "tau_dm"),
        ("/v1/radius/inverse", "ownship", "r_m"),
        ("/v1/radius/inverse", None, "budget"),  # answered "T_s", then 500 (issue 13)
    ],
)
def test_overflowing_inputs_name_the_input(api: Api, path: str, section: str | None, field: str) -> None:
    body = json.loads(json.dumps(RADIUS)) | {"budget": 20.0}
    if path == "/v1/radius":
        del body["budget"]
    (body if section is None else body[section])[field] = 1e308
    problem = _problem(api.client.post(path, json=body, headers=api.auth("auditor")), 422)
    assert problem["field"] == (field if section is None else f"{section}.{field}")
    assert "1000000000" in problem["detail"]  # the stated maximum


def test_domain_error_from_the_registry_names_the_field(world: World) -> None:
    api = world.api
    before = _snapshot(api)
    # a uav has no r_o: the registry refuses it and names the field
    r = api.client.post("/v1/vehicles", json={"id": "a9", "kind": "uav", "r_o": 3.0}, headers=api.auth("operator"))
    assert _problem(r, 422)["field"] == "r_o"
    # certifying a pair whose obstacle has no declared link names what is missing
    r = api.client.post("/v1/vehicles", json={"id": "a9", "kind": "uav", **{"r_m": 1.0}}, headers=api.auth("operator"))
    assert r.status_code == 201
    after_create = _snapshot(api)
    r = api.client.post(
        "/v1/certifications", json={"ownship_id": "a1", "obstacle_id": "a9"}, headers=api.auth("authority")
    )
    assert _problem(r, 422)["field"] in {"l", "v_m", "link"}
    assert _snapshot(api) == after_create != before


@pytest.mark.parametrize(
    ("method", "path"),
    [
        ("GET", "/v1/vehicles/nope"),
        ("PATCH", "/v1/vehicles/nope"),
        ("DELETE", "/v1/vehicles/nope"),
        ("GET", "/v1/vehicles/nope/links"),
        ("GET", "/v1/vehicles/nope/links/current"),
        ("GET", "/v1/operators/nope"),
        ("GET", "/v1/keys/nope"),
        ("POST", "/v1/keys/nope/revoke"),
        ("GET", "/v1/certifications/nope"),
        ("GET", "/v1/certifications?vehicle_id=nope"),
        ("GET", "/v1/certifications/in-force?ownship=a1&obstacle=nope"),
    ],
)
def test_unknown_ids_are_404(world: World, method: str, path: str) -> None:
    api = world.api
    body = {"v_m": 1.0} if method == "PATCH" else None
    problem = _problem(api.client.request(method, path, json=body, headers=api.auth("admin")), 404)
    assert problem["id"] == "nope"


def test_unknown_path_and_method_are_problems_too(api: Api) -> None:
    _problem(api.client.get("/v1/nothing-here"), 404)
    _problem(api.client.put("/v1/radius", json={}, headers=api.auth("auditor")), 405)


def test_unknown_ids_in_bodies_are_404_and_change_nothing(world: World) -> None:
    api = world.api
    before = _snapshot(api)
    r = api.client.post(
        "/v1/certifications/fleet", json={"vehicle_ids": ["a1", "ghost"]}, headers=api.auth("authority")
    )
    assert _problem(r, 404)["id"] == "ghost"
    r = api.client.post("/v1/keys", json={"role": "operator", "operator_id": "ghost"}, headers=api.auth("admin"))
    _problem(r, 404)
    assert _snapshot(api) == before


@pytest.mark.parametrize(
    ("path", "body", "role"),
    [
        ("/v1/vehicles", {"id": "a1", "kind": "uav"}, "operator"),
        ("/v1/operators", {"id": "op-a", "name": "again"}, "admin"),
        ("/v1/certifications/{cert_b}/revoke", {"reason": "x"}, "authority"),  # revoked in the test, then again
    ],
)
def test_duplicates_are_409_and_change_nothing(world: World, path: str, body: dict[str, Any], role: str) -> None:
    api = world.api
    url = path.format(**world.ids)
    if "revoke" in url:
        assert api.client.post(url, json=body, headers=api.auth(role)).status_code == 200
    before = _snapshot(api)
    _problem(api.client.post(url, json=body, headers=api.auth(role)), 409)
    assert _snapshot(api) == before


def test_stale_version_is_409(world: World) -> None:
    api = world.api
    before = _snapshot(api)
    r = api.client.patch("/v1/vehicles/a1", json={"v_m": 11.0, "expected_version": 7}, headers=api.auth("operator"))
    _problem(r, 409)
    assert _snapshot(api) == before


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=12,
)
_FUZZ_TARGETS = [
    "/v1/radius",
    "/v1/radius/inverse",
    "/v1/vehicles",
    "/v1/vehicles/a1/links",
    "/v1/certifications",
    "/v1/certifications/fleet",
    "/v1/keys",
    "/v1/operators",
]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    target=st.sampled_from(_FUZZ_TARGETS),
    body=_json_values
    | st.fixed_dictionaries({"ownship": _json_values, "obstacle": _json_values, "link": _json_values}),
)
def test_malformed_bodies_get_4xx_never_500(world: World, target: str, body: Any) -> None:
    """The client re-raises server exceptions, so a bug behind the last-resort handler fails this test."""
    api = world.api
    # json.dumps writes NaN and Infinity as bare tokens, which Python's JSON parser accepts: test them too.
    headers = api.auth("admin") | {"content-type": "application/json"}
    r = api.client.post(target, content=json.dumps(body), headers=headers)
    assert r.status_code < 500, r.text
    if r.status_code >= 400:
        assert r.headers["content-type"] == "application/problem+json"


_LEAVES = [(section, field) for section, fields in RADIUS.items() for field in fields]
_hostile = (
    st.floats(max_value=-1e-300)
    | st.sampled_from([float("nan"), float("inf"), float("-inf"), None, True, "1", [], {}])
    | st.text(max_size=3)
)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(leaf=st.sampled_from(_LEAVES), value=_hostile)
def test_one_hostile_leaf_in_a_valid_body_is_422_naming_it(api: Api, leaf: tuple[str, str], value: Any) -> None:
    section, field = leaf
    body = json.loads(json.dumps(RADIUS))
    body[section][field] = value
    headers = api.auth("auditor") | {"content-type": "application/json"}
    r = api.client.post("/v1/radius", content=json.dumps(body), headers=headers)
    problem = _problem(r, 422)
    # v_o: null means "not given", and then the obstacle as a whole lacks a way to give v_o
    expected = "obstacle" if (field, value) == ("v_o", None) else f"{section}.{field}"
    assert problem["field"] == expected


@pytest.mark.parametrize(
    "raw",
    [
        b"",
        b"{",
        b"not json",
        b"[]",
        b'{"ownship": 1}',
        b"\xff\xfe",
        b'{"a":' * 50 + b"1" + b"}" * 50,
        b'{"ownship": "\xff"}',  # not UTF-8: was an undocumented 400 (issue 13)
        b"[" * 100_000 + b"]" * 100_000,  # nested too deep: was an undocumented 400 (issue 13)
        b"[" * 1_000 + b"]" * 1_000,
    ],
)
def test_broken_json_is_422(api: Api, raw: bytes) -> None:
    r = api.client.post("/v1/radius", content=raw, headers=api.auth("auditor") | {"content-type": "application/json"})
    problem = _problem(r, 422)
    assert problem["field"] in {"body", "ownship", "obstacle", "link"}, problem
    assert problem["errors"], problem


def test_last_resort_handler_hides_the_traceback(api: Api) -> None:
    """A real bug becomes a plain 500 problem (not a traceback) when the server does not re-raise."""
    from fastapi.testclient import TestClient

    from utm.api import create_app

    app = create_app(api.settings)

    @app.get("/boom")
    async def boom() -> None:
        raise RuntimeError("secret internals")

    with TestClient(app, raise_server_exceptions=False) as client:
        r = client.get("/boom")
    problem = _problem(r, 500)
    assert "secret" not in r.text
    assert problem["type"] == "urn:utm:problem:internal-error"


def test_authentication_comes_before_validation(api: Api) -> None:
    """No key and a broken body: the answer is 401, so an anonymous caller learns nothing of the schema."""
    r = api.client.post("/v1/radius", json={"ownship": "?"})
    assert _problem(r, 401)["type"] == "urn:utm:problem:unauthenticated"
