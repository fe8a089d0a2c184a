"""Every route: 401 without a key, 403 for a role or operator it is not for, and nothing changes.

The table is checked against the app's routes, so a new route without a row fails here.
"""

from __future__ import annotations

import re
from typing import Any

import pytest
from sqlalchemy import func, select

from tests.api.conftest import LINK_B, Api, World
from utm.registry.models import ApiKey, Certificate, LinkStatistics, Operator, Vehicle

RADIUS = {
    "ownship": {"r_m": 5, "l": 5, "v_m": 10, "b": 3, "v_b": 3},
    "obstacle": {"r_o": 10, "v_o": 5, "b_o": 1, "v_bo": 1},
    "link": {"T_s": 0.01, "tau_dm": 1, "theta_m": 0.1},
}

# (method, path with {placeholders} filled from World.ids, body, roles refused).
# "operator" is op-a's key; every target belongs to op-b.
ROUTES: list[tuple[str, str, dict[str, Any] | None, tuple[str, ...]]] = [
    ("POST", "/v1/radius", RADIUS, ()),
    ("POST", "/v1/radius/inverse", RADIUS | {"budget": 20.0}, ()),
    ("GET", "/v1/formulas", None, ()),
    ("POST", "/v1/operators", {"id": "op-c", "name": "C"}, ("authority", "auditor", "operator")),
    ("GET", "/v1/operators", None, ("operator",)),
    ("GET", "/v1/operators/{op_b}", None, ("operator",)),
    ("POST", "/v1/keys", {"role": "auditor"}, ("authority", "auditor", "operator")),
    ("GET", "/v1/keys", None, ("authority", "auditor", "operator")),
    ("GET", "/v1/keys/{key_operator_b}", None, ("authority", "auditor", "operator")),
    ("POST", "/v1/keys/{key_operator_b}/revoke", None, ("authority", "auditor", "operator")),
    ("POST", "/v1/vehicles", {"id": "b9", "kind": "uav", "operator_id": "op-b"}, ("authority", "auditor", "operator")),
    ("GET", "/v1/vehicles?operator_id=op-b", None, ("operator",)),
    ("GET", "/v1/vehicles/{b1}", None, ("operator",)),
    ("PATCH", "/v1/vehicles/{b1}", {"v_m": 12.0}, ("authority", "auditor", "operator")),
    ("DELETE", "/v1/vehicles/{b1}", None, ("authority", "auditor", "operator")),
    ("POST", "/v1/vehicles/{b1}/transfer", {"operator_id": "op-a"}, ("authority", "auditor", "operator")),
    ("POST", "/v1/vehicles/{b1}/links", LINK_B, ("authority", "auditor", "operator")),
    ("GET", "/v1/vehicles/{b1}/links", None, ("operator",)),
    ("GET", "/v1/vehicles/{b1}/links/current", None, ("operator",)),
    ("POST", "/v1/certifications", {"ownship_id": "b1", "obstacle_id": "balloon"}, ("auditor", "operator")),
    ("POST", "/v1/certifications/fleet", {"vehicle_ids": ["b1", "balloon"]}, ("auditor", "operator")),
    ("GET", "/v1/certifications?vehicle_id=b1", None, ("operator",)),
    ("GET", "/v1/certifications/in-force?ownship=b1&obstacle=balloon", None, ("operator",)),
    ("GET", "/v1/certifications/{cert_b}", None, ("operator",)),
    ("GET", "/v1/certifications/{cert_b}/jws", None, ("operator",)),
    ("POST", "/v1/certifications/{cert_b}/revoke", {"reason": "test"}, ("auditor", "operator")),
    ("POST", "/v1/certifications/jobs", {"vehicle_ids": ["b1", "balloon"]}, ("auditor", "operator")),
    ("GET", "/v1/certifications/jobs", None, ("operator",)),
    ("GET", "/v1/certifications/jobs/{job}", None, ("operator",)),
    ("POST", "/v1/certifications/jobs/{job}/cancel", None, ("auditor", "operator")),
]
# Rows whose allowed roles are checked elsewhere: the world holds no job (a job would run in the background
# of every test's app and change what the 401/403 tests compare), so ``{job}`` names none and the allowed
# roles get 404 here; tests/api/test_certification_jobs.py reads and cancels real jobs with them.
ALLOWED_ELSEWHERE = {("GET", "/v1/certifications/jobs/{job}"), ("POST", "/v1/certifications/jobs/{job}/cancel")}
OPEN_WITHOUT_KEY = {("GET", "/healthz"), ("GET", "/.well-known/jwks.json"), ("GET", "/v1/certifications/revoked")}


_PARAMS = re.compile(r"\{[^}]+\}")


def _shape(path: str) -> str:
    """``/v1/vehicles/{vehicle_id}`` and ``/v1/vehicles/{}`` both become ``/v1/vehicles/{}``."""
    return _PARAMS.sub("{}", path.split("?")[0])


def test_table_covers_every_route(api: Api) -> None:
    paths = api.client.app.openapi()["paths"]  # type: ignore[attr-defined]
    served = {(m.upper(), _shape(p)) for p, ops in paths.items() for m in ops}
    table = {(m, _shape(p)) for m, p, _, _ in ROUTES} | OPEN_WITHOUT_KEY
    assert served - table == set(), "routes without a row in the auth table"
    assert table - served == set(), "rows for routes the app does not serve"


def _snapshot(api: Api) -> tuple[Any, ...]:
    with api.session() as s:
        tables = (Operator, ApiKey, Vehicle, LinkStatistics)
        counts = tuple(s.scalar(select(func.count()).select_from(t)) for t in tables)
        versions = tuple(s.execute(select(Vehicle.id, Vehicle.version, Vehicle.deleted_at).order_by(Vehicle.id)))
        certs = tuple(s.execute(select(Certificate.id, Certificate.status).order_by(Certificate.id)))
        keys = tuple(s.execute(select(ApiKey.id, ApiKey.revoked_at).order_by(ApiKey.id)))
    return counts, versions, certs, keys


@pytest.mark.parametrize(("method", "path", "body", "refused"), ROUTES, ids=[f"{m} {p}" for m, p, _, _ in ROUTES])
def test_no_key_is_401(
    world: World, method: str, path: str, body: dict[str, Any] | None, refused: tuple[str, ...]
) -> None:
    api = world.api
    before = _snapshot(api)
    url = path.format(**world.ids)
    for headers in ({}, {"Authorization": "Bearer utm_not-a-key"}, {"Authorization": "Basic dXNlcjpwdw=="}):
        r = api.client.request(method, url, json=body, headers=headers)
        assert r.status_code == 401, (headers, r.text)
        assert r.headers["content-type"] == "application/problem+json"
        assert r.headers["www-authenticate"] == "Bearer"
        assert r.json()["status"] == 401
    assert _snapshot(api) == before


@pytest.mark.parametrize(
    ("method", "path", "body", "role"),
    [(m, p, b, role) for m, p, b, refused in ROUTES for role in refused],
    ids=[f"{m} {p} as {role}" for m, p, _, refused in ROUTES for role in refused],
)
def test_wrong_role_or_operator_is_403_and_changes_nothing(
    world: World, method: str, path: str, body: dict[str, Any] | None, role: str
) -> None:
    api = world.api
    before = _snapshot(api)
    r = api.client.request(method, path.format(**world.ids), json=body, headers=api.auth(role))
    assert r.status_code == 403, r.text
    assert r.headers["content-type"] == "application/problem+json"
    assert r.json()["type"] == "urn:utm:problem:forbidden"
    assert _snapshot(api) == before


@pytest.mark.parametrize(
    ("method", "path", "body", "refused"),
    [r for r in ROUTES if (r[0], r[1]) not in ALLOWED_ELSEWHERE],
    ids=[f"{m} {p}" for m, p, _, _ in ROUTES if (m, p) not in ALLOWED_ELSEWHERE],
)
def test_allowed_roles_succeed(
    world: World, method: str, path: str, body: dict[str, Any] | None, refused: tuple[str, ...]
) -> None:
    """The same request with a role not in ``refused`` is accepted (so the 403s above are about the role)."""
    api = world.api
    allowed = next(r for r in ("admin", "authority", "operator_b", "auditor", "operator") if r not in refused)
    r = api.client.request(method, path.format(**world.ids), json=body, headers=api.auth(allowed))
    assert 200 <= r.status_code < 300, (allowed, r.text)


def test_healthz_needs_no_key(api: Api) -> None:
    r = api.client.get("/healthz")
    assert r.status_code == 200
    assert r.json()["status"] == "ok"
    assert r.json()["checks"] == {"registry": True}


def test_healthz_is_503_when_a_component_check_fails(api: Api) -> None:
    services = api.client.app.state.services  # type: ignore[attr-defined]
    services.health_checks["monitor"] = lambda: False
    r = api.client.get("/healthz")
    assert r.status_code == 503
    assert r.json()["status"] == "degraded"
    assert r.json()["checks"] == {"registry": True, "monitor": False}
