"""A revoked identity or an expired token loses its open streams: the alert SSE stream and the page's WebSocket.

Through a real uvicorn server on loopback (the streams are long-lived responses, which the in-process
test client does not deliver incrementally), with API keys and with access tokens.  Revoking through
the API clears this process's cache, so the stream stops at its next check (every second); revoking in
the database directly, as another process would, is seen within the cache TTL (5 s) plus that second.
Every wait is bounded by a client timeout; nothing here asserts a duration.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn
from fastapi import FastAPI
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from tests.api.tokens import AUD, ISS, Issuer
from tests.web.conftest import AIR, FRAME, Clock, _seed
from utm.api import Component, create_app
from utm.loopback import free_port
from utm.monitor import MonitorConfig, MonitorEngine
from utm.monitor.api import build_router
from utm.monitor.registry_source import SqlRegistry
from utm.monitor.service import Monitor, ServiceConfig
from utm.registry import keys
from utm.registry.db import unit_of_work
from utm.settings import Settings
from utm.transport import InMemoryBus
from utm.web import web_component

pytestmark = pytest.mark.integration
TIMEOUT = httpx.Timeout(5.0, read=20.0)  # a stream that never stops fails the test after 20 s


@dataclass
class Served:
    url: str
    secrets: dict[str, str]
    app: FastAPI

    def auth(self, role: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.secrets[role]}"}

    def key_id(self, role: str) -> str:
        with unit_of_work(self.app.state.services.sessions) as s:
            found = keys.authenticate(s, secret=self.secrets[role])
            assert found is not None
            return found.key_id

    def revoke_via_api(self, ident: str) -> None:
        r = httpx.post(f"{self.url}/v1/keys/{ident}/revoke", headers=self.auth("admin"), timeout=TIMEOUT)
        assert r.status_code == 200, r.text

    def revoke_in_database(self, ident: str) -> None:
        """As another process (or `utm keys revoke`) would: this service's cache is not cleared."""
        with unit_of_work(self.app.state.services.sessions) as s:
            keys.revoke_key(s, key_id=ident)

    def identity_of(self, subject: str) -> str:
        r = httpx.get(f"{self.url}/v1/keys?limit=1000", headers=self.auth("admin"), timeout=TIMEOUT)
        [row] = [k for k in r.json()["items"] if f"sub={subject} " in k["label"]]
        return str(row["id"])


@contextlib.contextmanager
def served(tmp_path: Path, issuer: Issuer) -> Iterator[Served]:
    clock = Clock()
    bus = InMemoryBus(clock_ns=clock)
    secrets: dict[str, str] = {}

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        _seed(app, secrets)
        cfg = ServiceConfig(AIR, FRAME, state_file=tmp_path / "open.json")
        mon = Monitor(
            MonitorEngine(MonitorConfig()), bus, SqlRegistry(app.state.services.sessions), cfg, clock_ns=clock
        )
        mon.start(thread=False)
        app.state.monitor = mon
        yield
        mon.stop()

    jwks = issuer.write(tmp_path / "jwks.json")
    settings = Settings(
        data_dir=tmp_path, database_url=None, jwt_jwks=str(jwks), jwt_issuer=ISS, jwt_audience=AUD, jwt_leeway_s=0
    )
    app = create_app(settings, components=[Component("monitor", lifespan, (build_router(),)), web_component(settings)])
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_config=None, lifespan="on"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.02)
    try:
        yield Served(f"http://127.0.0.1:{port}", secrets, app)
    finally:
        server.should_exit = True
        thread.join(timeout=30)


@pytest.fixture(scope="module")
def issuer() -> Issuer:
    return Issuer.new()


def _sse_until_end(url: str, headers: dict[str, str], act: Any) -> list[str]:
    """Open the alert stream, run ``act()`` once it is open, and return every line until the server ends it."""
    lines: list[str] = []
    with httpx.stream("GET", f"{url}/v1/alerts/stream", headers=headers, timeout=TIMEOUT) as resp:
        assert resp.status_code == 200
        it = resp.iter_lines()
        lines.append(next(it))
        assert lines[0].startswith(": utm alert stream")
        act()
        lines.extend(it)  # ends when the server ends the response; a read timeout fails the test
    return lines


def _error_event(lines: list[str]) -> dict[str, Any]:
    at = lines.index("event: error")
    data: dict[str, Any] = json.loads(lines[at + 1].removeprefix("data: "))
    return data


def test_sse_stream_of_a_revoked_key_ends(tmp_path: Path, issuer: Issuer) -> None:
    with served(tmp_path, issuer) as srv:
        ident = srv.key_id("auditor")
        lines = _sse_until_end(srv.url, srv.auth("auditor"), lambda: srv.revoke_via_api(ident))
        error = _error_event(lines)
        assert error["error"] == "unauthenticated" and "revoked" in error["detail"]
        assert httpx.get(f"{srv.url}/v1/alerts/stream", headers=srv.auth("auditor"), timeout=TIMEOUT).status_code == 401
        # another caller's stream is unaffected: it is still open after the revoked one ended
        with httpx.stream("GET", f"{srv.url}/v1/alerts/stream", headers=srv.auth("authority"), timeout=TIMEOUT) as r:
            assert r.status_code == 200 and next(r.iter_lines()).startswith(": utm alert stream")


def test_sse_stream_of_a_key_revoked_by_another_process_ends(tmp_path: Path, issuer: Issuer) -> None:
    with served(tmp_path, issuer) as srv:
        ident = srv.key_id("authority")
        lines = _sse_until_end(srv.url, srv.auth("authority"), lambda: srv.revoke_in_database(ident))
        assert "revoked" in _error_event(lines)["detail"]


def test_sse_stream_of_a_revoked_token_subject_ends(tmp_path: Path, issuer: Issuer) -> None:
    with served(tmp_path, issuer) as srv:
        headers = {"Authorization": f"Bearer {issuer.token('utm.auditor', sub='sse-sub')}"}
        lines = _sse_until_end(srv.url, headers, lambda: srv.revoke_via_api(srv.identity_of("sse-sub")))
        assert "revoked" in _error_event(lines)["detail"]


def test_sse_stream_ends_when_its_token_expires(tmp_path: Path, issuer: Issuer) -> None:
    with served(tmp_path, issuer) as srv:
        headers = {"Authorization": f"Bearer {issuer.token('utm.operator', utm_operator='op-a', lifetime=3)}"}
        lines = _sse_until_end(srv.url, headers, lambda: None)
        assert "expired" in _error_event(lines)["detail"]


def _ws_until_closed(srv: Served, secret: str, act: Any) -> tuple[int | None, list[Any]]:
    got: list[Any] = []
    with connect(srv.url.replace("http", "ws") + "/v1/live", open_timeout=10, close_timeout=5) as ws:
        ws.send(json.dumps({"type": "auth", "key": secret}))
        hello = json.loads(ws.recv(timeout=10))
        assert hello["type"] == "hello", hello
        act()
        try:
            while True:
                msg = ws.recv(timeout=20)  # a stream that never stops fails with TimeoutError
                got.append(json.loads(msg) if isinstance(msg, str) else msg)
        except ConnectionClosed as closed:
            return (closed.rcvd.code if closed.rcvd else None), got


def test_websocket_of_a_revoked_token_subject_closes_4401(tmp_path: Path, issuer: Issuer) -> None:
    with served(tmp_path, issuer) as srv:
        token = issuer.token("utm.authority", sub="ws-sub", kid="ec-1")
        code, got = _ws_until_closed(srv, token, lambda: srv.revoke_via_api(srv.identity_of("ws-sub")))
        assert code == 4401
        assert got[-1]["type"] == "error" and "revoked" in got[-1]["detail"]


def test_websocket_of_a_key_revoked_by_another_process_closes_4401(tmp_path: Path, issuer: Issuer) -> None:
    with served(tmp_path, issuer) as srv:
        ident = srv.key_id("operator_a")
        code, got = _ws_until_closed(srv, srv.secrets["operator_a"], lambda: srv.revoke_in_database(ident))
        assert code == 4401 and "revoked" in got[-1]["detail"]


def test_websocket_closes_when_its_token_expires(tmp_path: Path, issuer: Issuer) -> None:
    with served(tmp_path, issuer) as srv:
        code, got = _ws_until_closed(srv, issuer.token("utm.admin", lifetime=3), lambda: None)
        assert code == 4401 and "expired" in got[-1]["detail"]


def test_a_token_without_a_utm_scope_gets_no_stream(tmp_path: Path, issuer: Issuer) -> None:
    with served(tmp_path, issuer) as srv:
        token = issuer.token("openid profile", sub="nobody-in-utm")
        r = httpx.get(f"{srv.url}/v1/alerts/stream", headers={"Authorization": f"Bearer {token}"}, timeout=TIMEOUT)
        assert r.status_code == 403 and "exactly one utm scope" in r.json()["detail"]
        with connect(srv.url.replace("http", "ws") + "/v1/live", open_timeout=10, close_timeout=5) as ws:
            ws.send(json.dumps({"type": "auth", "key": token}))
            error = json.loads(ws.recv(timeout=10))
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=10)
        assert error["error"] == "forbidden" and "utm scope" in error["detail"]
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 4403
