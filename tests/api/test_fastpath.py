"""The ``POST /v1/radius`` fast path answers exactly what the route answers, and only what passes every check.

Two apps on copies of one registry, one with the fast path (the default) and one without
(``UTM_API_FAST_PATH=false``), get the same requests; status, headers that matter and body bytes must
be equal.  The fast path's counters show which requests it answered itself.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from tests.api.conftest import Template
from utm.api import create_app
from utm.api.fastpath import RadiusFastPath
from utm.settings import Settings

BODY: dict[str, Any] = {
    "ownship": {"r_m": 5, "l": 5, "v_m": 10, "b": 5, "v_b": 6},
    "obstacle": {"r_o": 10, "v_o": 5, "b_o": 2, "v_bo": 5},
    "link": {"T_s": 0.01, "tau_dm": 2, "theta_m": 0.2},
}


def _client(template: Template, folder: Path, **overrides: Any) -> TestClient:
    folder.mkdir()
    shutil.copy(template.path, folder / "utm.sqlite3")
    settings = Settings(data_dir=folder, database_url=None, **overrides)
    return TestClient(create_app(settings), raise_server_exceptions=True)


def _fast_path(client: TestClient) -> RadiusFastPath:
    layer: Any = client.app.middleware_stack  # type: ignore[attr-defined]
    while not isinstance(layer, RadiusFastPath):
        layer = layer.app
    return layer


@pytest.fixture
def pair(tmp_path: Path, seeded: Template) -> Iterator[tuple[TestClient, TestClient, dict[str, str]]]:
    with (
        _client(seeded, tmp_path / "fast") as fast,
        _client(seeded, tmp_path / "slow", api_fast_path=False) as slow,
    ):
        yield fast, slow, seeded.secrets


def _same(fast: TestClient, slow: TestClient, content: bytes, headers: dict[str, str]) -> int:
    a = fast.post("/v1/radius", content=content, headers=headers)
    b = slow.post("/v1/radius", content=content, headers=headers)
    assert (a.status_code, a.headers.get("content-type"), a.headers.get("www-authenticate")) == (
        b.status_code,
        b.headers.get("content-type"),
        b.headers.get("www-authenticate"),
    ), (a.text, b.text)
    assert a.content == b.content
    return a.status_code


def _variants() -> list[tuple[str, bytes]]:
    out: list[tuple[str, bytes]] = [("table I case C", json.dumps(BODY).encode())]
    out.append(("formula 1", json.dumps({**BODY, "formula": "quan-fu-cai-2022/theorem-2"}).encode()))
    uav = {**BODY, "obstacle": {"r_o": 10, "v_m_o": 5, "l_o": 7, "b_o": 2, "v_bo": 5}}
    out.append(("obstacle UAV", json.dumps(uav).encode()))
    out.append(("a risk", json.dumps({**BODY, "risk_per_hour": 1e-6}).encode()))
    out.append(("floats", json.dumps({**BODY, "link": {"T_s": 0.0123456789, "tau_dm": 1e-7, "theta_m": 0.3}}).encode()))
    for name, body in (
        ("string number", {**BODY, "link": {**BODY["link"], "T_s": "0.01"}}),
        ("too small T_s", {**BODY, "link": {**BODY["link"], "T_s": 1e-9}}),
        ("unknown field", {**BODY, "extra": 1}),
        ("missing link", {k: v for k, v in BODY.items() if k != "link"}),
        ("both v_o and v_m_o", {**BODY, "obstacle": {**BODY["obstacle"], "v_m_o": 5, "l_o": 7}}),
        ("boolean", {**BODY, "ownship": {**BODY["ownship"], "b": True}}),
        ("theta_m one", {**BODY, "link": {**BODY["link"], "theta_m": 1}}),
        ("unknown formula", {**BODY, "formula": "nope"}),
        ("a list", [BODY]),
    ):
        out.append((name, json.dumps(body).encode()))
    text = json.dumps(BODY)
    out.append(("duplicate key", ('{"link": {"T_s": -1}, ' + text[1:]).encode()))  # the last one counts
    out.append(("escaped key", text.replace('"r_m"', '"\\u0072_m"').replace(": 0.01", ": 1E-2").encode()))
    out.append(("NaN", text.replace("10", "NaN", 1).encode()))
    out.append(("huge exponent", text.replace("10", "1e400", 1).encode()))
    out.append(("lone surrogate", json.dumps({**BODY, "formula": "\ud800"}).encode()))
    out.append(("malformed", b'{"ownship": '))
    out.append(("not UTF-8", b'{"ownship": "\xff"}'))
    out.append(("empty", b""))
    return out


def test_the_fast_path_answers_as_the_route_does(pair: tuple[TestClient, TestClient, dict[str, str]]) -> None:
    fast, slow, secrets = pair
    auth = {"Authorization": f"Bearer {secrets['auditor']}", "Content-Type": "application/json"}
    assert _same(fast, slow, json.dumps(BODY).encode(), auth) == 200  # the first sight of the key: the route
    counter = _fast_path(fast)
    answered = counter.answered
    statuses = {name: _same(fast, slow, content, auth) for name, content in _variants()}
    assert {name for name, status in statuses.items() if status == 200} == {
        "table I case C",
        "formula 1",
        "obstacle UAV",
        "a risk",
        "floats",
        "duplicate key",
        "escaped key",
    }, statuses
    assert set(statuses.values()) == {200, 422}, statuses
    assert counter.answered - answered == 7  # every valid request, and no other, answered by the fast path


@pytest.mark.parametrize(
    "headers",
    [
        {},
        {"Authorization": "Bearer utm_not-a-key-of-this-registry-at-all-000000"},
        {"Authorization": "Basic dXNlcjpwYXNz"},
        {"Authorization": "Bearer "},
    ],
    ids=["no credential", "unknown key", "not bearer", "empty bearer"],
)
def test_credentials_are_checked_alike(
    pair: tuple[TestClient, TestClient, dict[str, str]], headers: dict[str, str]
) -> None:
    fast, slow, _ = pair
    assert _same(fast, slow, json.dumps(BODY).encode(), {"Content-Type": "application/json", **headers}) == 401
    assert _fast_path(fast).answered == 0


def test_other_content_types_and_chunked_bodies_go_to_the_route(
    pair: tuple[TestClient, TestClient, dict[str, str]],
) -> None:
    fast, slow, secrets = pair
    auth = {"Authorization": f"Bearer {secrets['auditor']}"}
    content = json.dumps(BODY).encode()
    _same(fast, slow, content, {**auth, "Content-Type": "application/json"})  # cache the key
    answered = _fast_path(fast).answered
    for content_type in ("text/plain", "application/merge-patch+json", "application/json; charset=utf-8"):
        _same(fast, slow, content, {**auth, "Content-Type": content_type})
    chunked = {**auth, "Content-Type": "application/json"}
    r = fast.post("/v1/radius", content=iter([content[:10], content[10:]]), headers=chunked)  # no length
    assert r.status_code == 200 and r.json() == slow.post("/v1/radius", json=BODY, headers=auth).json()
    assert _fast_path(fast).answered - answered == 1  # only the charset variant, which is JSON


def test_a_body_over_the_limit_gets_the_413_of_the_route(tmp_path: Path, seeded: Template) -> None:
    content = json.dumps(BODY).encode()
    padded = content + b" " * (1025 - len(content))  # valid JSON, one byte over the smallest limit
    with (
        _client(seeded, tmp_path / "fast", max_body_bytes=1024) as fast,
        _client(seeded, tmp_path / "slow", max_body_bytes=1024, api_fast_path=False) as slow,
    ):
        auth = {"Authorization": f"Bearer {seeded.secrets['auditor']}", "Content-Type": "application/json"}
        assert _same(fast, slow, content, auth) == 200  # caches the key
        assert _same(fast, slow, content[:-1] + b" " * 1 + content[-1:], auth) == 200
        assert _fast_path(fast).answered == 1
        assert _same(fast, slow, padded, auth) == 413
        assert _fast_path(fast).answered == 1


def test_a_revoked_key_stops_at_once_on_the_fast_path(
    pair: tuple[TestClient, TestClient, dict[str, str]],
) -> None:
    fast, _, secrets = pair
    admin = {"Authorization": f"Bearer {secrets['admin']}"}
    auth = {"Authorization": f"Bearer {secrets['auditor']}"}
    assert fast.post("/v1/radius", json=BODY, headers=auth).status_code == 200
    assert fast.post("/v1/radius", json=BODY, headers=auth).status_code == 200
    assert _fast_path(fast).answered == 1
    key_id = next(k["id"] for k in fast.get("/v1/keys", headers=admin).json()["items"] if k["label"] == "test auditor")
    assert fast.post(f"/v1/keys/{key_id}/revoke", headers=admin).status_code == 200
    r = fast.post("/v1/radius", json=BODY, headers=auth)
    assert r.status_code == 401 and r.headers["content-type"] == "application/problem+json"


def test_the_rate_limit_counts_each_request_once(tmp_path: Path, seeded: Template) -> None:
    with (
        _client(seeded, tmp_path / "fast", rate_limit="3/minute") as fast,
        _client(seeded, tmp_path / "slow", rate_limit="3/minute", api_fast_path=False) as slow,
    ):
        auth = {"Authorization": f"Bearer {seeded.secrets['auditor']}", "Content-Type": "application/json"}
        bad = json.dumps({**BODY, "extra": 1}).encode()
        good = json.dumps(BODY).encode()
        # the route (first sight), a refused body (the route, counted once), the fast path; then over the limit
        assert [_same(fast, slow, c, auth) for c in (good, bad, good)] == [200, 422, 200]
        assert _fast_path(fast).answered == 1
        a = fast.post("/v1/radius", content=good, headers=auth)
        b = slow.post("/v1/radius", content=good, headers=auth)
        assert a.status_code == b.status_code == 429
        assert a.headers["content-type"] == b.headers["content-type"] == "application/problem+json"
        assert int(a.headers["retry-after"]) >= 1
        drop = ("detail", "retry_after")
        assert {k: v for k, v in a.json().items() if k not in drop} == {
            k: v for k, v in b.json().items() if k not in drop
        }
