"""What one caller may cost the service (issue 13, "the API, probed route by route"): each reproduction is a test.

Offsets and limits, list parameters, body size, rate limit, CPU-heavy handlers
off the event loop, the 500 that dropped a kept-alive connection, ``at=91``,
``OPTIONS``'s ``Allow``, and ``UTM_BOOTSTRAP_ADMIN_KEY``.  The body limit, the
500 and the event loop are tried through a real uvicorn on loopback.
"""

from __future__ import annotations

import asyncio
import gc
import json
import shutil
import socket
import threading
import warnings
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi import APIRouter
from fastapi.testclient import TestClient

import utm.api.routes.radius as radius_routes
from tests.api.conftest import Api, Template, World
from tests.api.served import free_port, serving
from tests.api.stores import SERVERS, rate_limit_store
from tests.api.test_auth_table import RADIUS
from utm.api import Component, create_app
from utm.api.deps import PrincipalDep
from utm.api.limits import RateLimitedError, RateLimiter
from utm.api.models import MAX_FLEET
from utm.errors import DomainError
from utm.settings import Settings

pytestmark = pytest.mark.integration

HUGE = str(2**64)  # 18446744073709551616: any offset >= 2^63 answered 500


def _problem(r: httpx.Response, status: int) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    body: dict[str, Any] = r.json()
    assert body["status"] == status and body["type"].startswith("urn:utm:problem:")
    return body


@contextmanager
def _app(template: Template, tmp_path: Path, **settings: Any) -> Iterator[tuple[TestClient, dict[str, str]]]:
    shutil.copy(template.path, tmp_path / "utm.sqlite3")
    app = create_app(Settings(data_dir=tmp_path, database_url=None, **settings))
    with TestClient(app, raise_server_exceptions=True) as client:
        yield client, {role: f"Bearer {secret}" for role, secret in template.secrets.items()}


# -- offsets and limits -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "path",
    [
        "/v1/operators",
        "/v1/keys",
        "/v1/vehicles",
        "/v1/certifications?vehicle_id=a1",
        "/v1/vehicles/a1/links",
    ],
)
@pytest.mark.parametrize(
    ("name", "value"), [("offset", HUGE), ("offset", str(2**63)), ("offset", "-1"), ("limit", "0"), ("limit", "1001")]
)
def test_every_offset_and_limit_is_validated(world: World, path: str, name: str, value: str) -> None:
    api = world.api
    sep = "&" if "?" in path else "?"
    r = api.client.get(f"{path}{sep}{name}={value}", headers=api.auth("admin"))
    assert _problem(r, 422)["field"] == name


def test_the_largest_offset_is_an_empty_page(world: World) -> None:
    api = world.api
    r = api.client.get("/v1/vehicles?offset=1000000000", headers=api.auth("admin"))
    assert r.status_code == 200, r.text
    assert r.json()["items"] == [] and r.json()["total"] == 4


def test_expected_version_beyond_the_database_is_refused(world: World) -> None:
    api = world.api
    r = api.client.delete(f"/v1/vehicles/a1?expected_version={HUGE}", headers=api.auth("operator"))
    assert _problem(r, 422)["field"] == "expected_version"
    r = api.client.patch("/v1/vehicles/a1", json={"expected_version": 2**63}, headers=api.auth("operator"))
    assert _problem(r, 422)["field"] == "expected_version"
    assert api.client.get("/v1/vehicles/a1", headers=api.auth("operator")).status_code == 200


# -- list parameters --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "parameters",
    [["theta_m"] * 30_000, ["tau_dm", "tau_dm"], ["tau_dm", "theta_m", "b", "b_o", "T_s", "n_max", "b"]],
)
def test_inverse_parameters_are_distinct_and_bounded(api: Api, parameters: list[str]) -> None:
    body = {**RADIUS, "budget": 20.0, "parameters": parameters}
    problem = _problem(api.client.post("/v1/radius/inverse", json=body, headers=api.auth("auditor")), 422)
    assert problem["field"] == "parameters"


def test_every_inverse_parameter_at_once_is_answered(api: Api) -> None:
    body = {**RADIUS, "budget": 20.0, "parameters": ["tau_dm", "theta_m", "b", "b_o", "T_s", "n_max"]}
    r = api.client.post("/v1/radius/inverse", json=body, headers=api.auth("auditor"))
    assert r.status_code == 200, r.text
    assert [a["parameter"] for a in r.json()["answers"]] == body["parameters"]


def test_duplicate_fleet_ids_are_refused(world: World) -> None:
    api = world.api
    body = {"vehicle_ids": ["a1", "a2", "a1"]}
    r = api.client.post("/v1/certifications/fleet", json=body, headers=api.auth("authority"))
    assert _problem(r, 422)["field"] == "vehicle_ids"


# -- CPU-heavy handlers off the event loop ----------------------------------------------------------


def test_an_inverse_design_does_not_hold_up_other_callers(
    seeded: Template, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """While an inverse design computes, another request is answered: the design is not on the event loop.

    The design's core call waits (bounded) until the other request has been answered; on the event
    loop, that request could not be answered until the wait ran out, and the test fails on ``answered``.
    """
    started, answered = threading.Event(), threading.Event()
    waited: list[bool] = []
    real = radius_routes.max_tolerable_held_age

    def held_up(*args: Any, **kwargs: Any) -> Any:
        started.set()
        waited.append(answered.wait(timeout=20))
        return real(*args, **kwargs)

    monkeypatch.setattr(radius_routes, "max_tolerable_held_age", held_up)
    shutil.copy(seeded.path, tmp_path / "utm.sqlite3")
    auth = {"Authorization": f"Bearer {seeded.secrets['auditor']}"}
    with serving(create_app(Settings(data_dir=tmp_path, database_url=None))) as base:
        results: dict[str, httpx.Response] = {}

        def design() -> None:
            body = {**RADIUS, "budget": 20.0, "parameters": ["tau_dm"]}
            results["design"] = httpx.post(f"{base}/v1/radius/inverse", json=body, headers=auth, timeout=60)

        worker = threading.Thread(target=design)
        worker.start()
        assert started.wait(timeout=20), "the inverse design never started"
        other = httpx.post(f"{base}/v1/radius", json=RADIUS, headers=auth, timeout=60)
        assert other.status_code == 200, other.text
        answered.set()
        worker.join(timeout=60)
    assert waited == [True], "the other request was answered only after the design gave up waiting"
    assert results["design"].status_code == 200, results["design"].text


# -- request body limit -----------------------------------------------------------------------------


def _raw_exchange(base: str, head: bytes, body_parts: list[bytes]) -> bytes:
    """Send ``head`` and then ``body_parts`` on one socket as long as the server reads; return what it answered."""
    host, port = base.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=20) as sock:
        sock.sendall(head)
        for part in body_parts:
            try:
                sock.sendall(part)
            except (BrokenPipeError, ConnectionResetError):
                break
        sock.shutdown(socket.SHUT_WR)
        chunks = []
        while chunk := sock.recv(65536):
            chunks.append(chunk)
    return b"".join(chunks)


def test_a_body_over_the_limit_is_413_without_reading_it(seeded: Template, tmp_path: Path) -> None:
    shutil.copy(seeded.path, tmp_path / "utm.sqlite3")
    secret = seeded.secrets["auditor"]
    with serving(create_app(Settings(data_dir=tmp_path, database_url=None, max_body_bytes=64 * 1024))) as base:
        # Content-Length says 10 MB: answered before a byte of the body is sent.
        r = httpx.post(
            f"{base}/v1/radius",
            content=b"{" + b" " * 10_000_000 + b"}",
            headers={"Authorization": f"Bearer {secret}", "Content-Type": "application/json"},
        )
        problem = _problem(r, 413)
        assert problem["max_bytes"] == 64 * 1024
        assert r.headers["connection"] == "close"
        head = (
            f"POST /v1/radius HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {secret}\r\n"
            "Content-Type: application/json\r\nContent-Length: 10000000\r\n\r\n"
        ).encode()
        answer = _raw_exchange(base, head, [])  # no body at all: the answer cannot have waited for it
        assert answer.startswith(b"HTTP/1.1 413 "), answer[:200]
        assert b"application/problem+json" in answer

        # Chunked, no length: refused once the bytes read pass the limit.
        def chunks() -> Iterator[bytes]:
            yield b'{"ownship": "'
            for _ in range(1000):
                yield b"x" * 16384

        r = httpx.post(
            f"{base}/v1/radius",
            content=chunks(),
            headers={"Authorization": f"Bearer {secret}", "Content-Type": "application/json"},
        )
        _problem(r, 413)
        assert r.headers["connection"] == "close"
        # and the service is fine afterwards
        r = httpx.post(f"{base}/v1/radius", json=RADIUS, headers={"Authorization": f"Bearer {secret}"})
        assert r.status_code == 200, r.text


def test_the_largest_fleet_request_fits_the_default_limit(world: World) -> None:
    api = world.api
    ids = [f"{k:04d}" + "x" * 60 for k in range(MAX_FLEET)]  # 1,000 ids of 64 characters
    body = {"vehicle_ids": ids, "formula": "utm/held-age-bound", "risk_per_hour": 1e-6, "validity_s": 86400.0}
    raw = json.dumps(body).encode()
    assert len(raw) < Settings().max_body_bytes / 10
    r = api.client.post(
        "/v1/certifications/fleet", content=raw, headers=api.auth("authority") | {"content-type": "application/json"}
    )
    assert r.status_code == 404, r.text  # read and checked: the first id is unknown


# -- an unexpected error keeps the protocol sane ----------------------------------------------------


def test_a_500_is_problem_json_and_closes_the_connection(seeded: Template, tmp_path: Path) -> None:
    """After a 500 the server drops the connection; the answer says so, so the client does not reuse it."""
    from fastapi import APIRouter

    boom = APIRouter()

    @boom.get("/boom")
    async def explode() -> None:
        raise RuntimeError("secret internals")

    shutil.copy(seeded.path, tmp_path / "utm.sqlite3")
    app = create_app(Settings(data_dir=tmp_path, database_url=None), components=[Component("boom", routers=[boom])])
    with serving(app) as base, httpx.Client(base_url=base, timeout=20) as client:
        r = client.get("/boom")
        problem = _problem(r, 500)
        assert "secret" not in r.text and problem["type"] == "urn:utm:problem:internal-error"
        assert r.headers["connection"] == "close"
        # the same client goes on, on a new connection, instead of failing on a reset one
        assert client.get("/healthz").status_code == 200


# -- rate limit -------------------------------------------------------------------------------------


def test_rate_limit_per_identity_answers_429_with_retry_after(seeded: Template, tmp_path: Path) -> None:
    with _app(seeded, tmp_path, rate_limit="3/minute") as (client, auth):
        for _ in range(3):
            assert client.get("/v1/formulas", headers={"Authorization": auth["auditor"]}).status_code == 200
        r = client.post("/v1/radius", json=RADIUS, headers={"Authorization": auth["auditor"]})
        problem = _problem(r, 429)
        assert 1 <= int(r.headers["retry-after"]) <= 60
        assert problem["retry_after"] == int(r.headers["retry-after"])
        # another identity has its own count; an anonymous call is still 401, and health is not limited
        assert client.get("/v1/formulas", headers={"Authorization": auth["admin"]}).status_code == 200
        assert client.get("/v1/formulas").status_code == 401
        assert client.get("/healthz").status_code == 200


def test_rate_limit_off(seeded: Template, tmp_path: Path) -> None:
    with _app(seeded, tmp_path, rate_limit="off") as (client, auth):
        statuses = {
            client.get("/v1/formulas", headers={"Authorization": auth["auditor"]}).status_code for _ in range(50)
        }
    assert statuses == {200}


@pytest.mark.parametrize("kind", sorted(SERVERS))
def test_limiters_on_one_store_share_each_identitys_count(kind: str) -> None:
    """Two limiters on one Redis or memcached, as two workers of `utm serve --workers 2` have: one count."""

    async def hits(limiters: list[RateLimiter], identity: str, n: int) -> list[int]:
        out = []
        for k in range(n):
            try:
                await limiters[k % 2].check(identity)
                out.append(200)
            except RateLimitedError as exc:
                assert 1 <= exc.retry_after <= 3600
                out.append(429)
        return out

    async def both(uri: str) -> tuple[list[int], list[int]]:
        limiters = [RateLimiter("4/hour", uri), RateLimiter("4/hour", uri)]  # in the loop: clients bind to it
        for limiter in limiters:
            await limiter.require_store()
        return await hits(limiters, "key_a", 7), await hits(limiters, "key_b", 2)

    with rate_limit_store(kind) as uri:
        a, b = asyncio.run(asyncio.wait_for(both(uri), timeout=30))
        # `limits` has no close for its clients: their sockets go with the limiters, here rather than in a
        # later test (a worker's stay open until it exits)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ResourceWarning)
            gc.collect()
    assert a == [200] * 4 + [429] * 3
    assert b == [200] * 2  # another identity counts apart


def test_a_store_that_does_not_answer_stops_the_start(seeded: Template, tmp_path: Path) -> None:
    nowhere = f"redis://127.0.0.1:{free_port()}"  # nothing listens there
    store = r"UTM_RATE_LIMIT_STORAGE: the rate-limit store redis://127\.0\.0\.1:\d+ does not answer"
    with (
        pytest.raises(DomainError, match=store),
        _app(seeded, tmp_path, rate_limit="9/second", rate_limit_storage=nowhere),
    ):
        pass


def test_a_store_that_stops_answering_is_a_500_never_a_skipped_limit(seeded: Template, tmp_path: Path) -> None:
    shutil.copy(seeded.path, tmp_path / "utm.sqlite3")
    auth = {"Authorization": f"Bearer {seeded.secrets['auditor']}"}
    with ExitStack() as store_up:
        store = store_up.enter_context(rate_limit_store("redis"))
        settings = Settings(data_dir=tmp_path, database_url=None, rate_limit="100/hour", rate_limit_storage=store)
        with serving(create_app(settings)) as base:
            for path in ("the route (first sight of the key)", "the fast path"):
                with httpx.Client(base_url=base, timeout=20) as client:
                    assert client.post("/v1/radius", json=RADIUS, headers=auth).status_code == 200, path
            store_up.close()  # the store stops
            for _ in range(2):  # the fast path hands the failure to the route, which answers the one 500
                with httpx.Client(base_url=base, timeout=20) as client:
                    _problem(client.post("/v1/radius", json=RADIUS, headers=auth), 500)
            with warnings.catch_warnings():  # the clients' sockets to the stopped store (see above)
                warnings.simplefilter("ignore", ResourceWarning)
                gc.collect()


def test_a_bad_rate_limit_setting_is_refused() -> None:
    with pytest.raises(ValueError, match="not a rate limit"):
        Settings(rate_limit="many per day")


# -- at=91, OPTIONS ---------------------------------------------------------------------------------


@pytest.mark.parametrize("at", ["91", "1700000000", "91.5", "yesterday"])
def test_a_number_is_not_a_time(world: World, at: str) -> None:
    api = world.api
    r = api.client.get(f"/v1/certifications/in-force?ownship=a1&obstacle=b1&at={at}", headers=api.auth("admin"))
    problem = _problem(r, 422)
    assert problem["field"] == "at" and "ISO 8601" in problem["detail"]
    link = {"T_s": 0.01, "tau_dm": 1.0, "theta_m": 0.1, "b_o": 1.0, "v_bo": 1.0, "observed_at": 91}
    r = api.client.post("/v1/vehicles/a1/links", json=link, headers=api.auth("operator"))
    assert _problem(r, 422)["field"] == "observed_at"


def test_an_iso_time_is_read(world: World) -> None:
    api = world.api
    r = api.client.get(
        "/v1/certifications/in-force?ownship=a1&obstacle=b1&at=2030-01-01T00:00:00Z", headers=api.auth("admin")
    )
    assert r.status_code == 200 and r.json()["at"] == "2030-01-01T00:00:00Z", r.text


@pytest.mark.parametrize(
    ("path", "allow"),
    [
        ("/v1/vehicles/a1", "DELETE, GET, PATCH"),
        ("/v1/vehicles", "GET, POST"),
        ("/v1/vehicles/a1/links", "GET, POST"),
        ("/v1/radius", "POST"),
    ],
)
def test_options_and_wrong_methods_name_every_allowed_method(api: Api, path: str, allow: str) -> None:
    for method in ("OPTIONS", "PUT"):
        r = api.client.request(method, path, headers=api.auth("admin"))
        _problem(r, 405)
        assert r.headers["allow"] == allow


# -- UTM_BOOTSTRAP_ADMIN_KEY ------------------------------------------------------------------------


def test_bootstrap_admin_key_is_installed_on_a_fresh_install_only(tmp_path: Path) -> None:
    chosen = "utm_" + "b" * 40
    settings = Settings(data_dir=tmp_path, database_url=None, bootstrap_admin_key=chosen)
    for _ in range(2):  # a restart with the variable still set adds nothing
        with TestClient(create_app(settings)) as client:
            r = client.get("/v1/keys", headers={"Authorization": f"Bearer {chosen}"})
            assert r.status_code == 200, r.text
            assert [k["label"] for k in r.json()["items"]] == ["bootstrap"]


def test_a_weak_bootstrap_admin_key_stops_the_start(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, database_url=None, bootstrap_admin_key="changeme")
    with pytest.raises(Exception, match="bootstrap_admin_key"), TestClient(create_app(settings)):
        pass


def test_allow_names_the_paths_own_methods(api: Api) -> None:
    # /v1/certifications/{certificate_id} (GET) matches this path too, but it is not this path's template
    r = api.client.options("/v1/certifications/fleet", headers=api.auth("admin"))
    assert _problem(r, 405) and r.headers["allow"] == "POST"


_counted = APIRouter()


@_counted.get("/v1/counted")
async def _counted_route(principal: PrincipalDep) -> str:
    return principal.key_id


def test_every_authenticated_route_counts_a_components_too(seeded: Template, tmp_path: Path) -> None:
    shutil.copy(seeded.path, tmp_path / "utm.sqlite3")
    app = create_app(
        Settings(data_dir=tmp_path, database_url=None, rate_limit="2/minute"),
        components=[Component("counted", routers=[_counted])],
    )
    auth = {"Authorization": f"Bearer {seeded.secrets['auditor']}"}
    with TestClient(app) as client:
        assert [client.get("/v1/counted", headers=auth).status_code for _ in range(3)] == [200, 200, 429]
        assert client.get("/v1/formulas", headers=auth).status_code == 429  # one count per identity
        assert [client.get("/healthz").status_code for _ in range(3)] == [200, 200, 200]


def test_the_document_states_every_general_problem_of_each_operation() -> None:
    from utm.api.openapi import export_openapi

    doc = export_openapi()["openapi.json"]
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            statuses = set(op["responses"])
            assert "500" in statuses, (method, path)
            if op.get("security"):
                assert {"401", "403", "429"} <= statuses, (method, path)
                assert "Retry-After" in op["responses"]["429"]["headers"], (method, path)
            if "requestBody" in op:
                assert {"413", "422"} <= statuses, (method, path)
            for status, response in op["responses"].items():
                if status[0] in "45" and (path, status) != ("/healthz", "503"):  # the health document itself
                    assert list(response["content"]) == ["application/problem+json"], (method, path, status)


@pytest.mark.parametrize("path", ["/v1/radius", "/v1/radius/inverse"])
def test_a_subnormal_risk_is_refused(api: Api, path: str) -> None:
    # found by the long schemathesis run: risk_per_hour=5e-324 made formula 2's n_max search take log(0), a 500
    body = {**RADIUS, "risk_per_hour": 5e-324} | ({"budget": 20.0} if path.endswith("inverse") else {})
    problem = _problem(api.client.post(path, json=body, headers=api.auth("auditor")), 422)
    assert problem["field"] == "risk_per_hour"
    r = api.client.post(path, json=body | {"risk_per_hour": 1e-12}, headers=api.auth("auditor"))
    assert r.status_code == 200, r.text
