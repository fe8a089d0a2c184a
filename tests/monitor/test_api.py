"""The monitor's REST endpoints inside the real app (registry on SQLite, monitor over the bus twin)."""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

from fastapi import FastAPI
from fastapi.testclient import TestClient

from tests.monitor.test_service import AIR, FRAME, Clock, state
from tests.scrape import sample, types
from utm.api import Component, create_app
from utm.monitor import MonitorConfig, MonitorEngine
from utm.monitor.api import build_router
from utm.monitor.registry_source import SqlRegistry
from utm.monitor.service import Monitor, ServiceConfig
from utm.registry import certification, keys, links, operators, vehicles
from utm.registry.db import unit_of_work
from utm.settings import Settings
from utm.transport import InMemoryBus
from utm.wire import encode
from utm.wire import keys as wkeys

S = 1_000_000_000


@contextlib.contextmanager
def started(tmp_path: Path) -> Iterator[tuple[TestClient, dict[str, str], Monitor, InMemoryBus, Clock]]:
    clock = Clock()
    bus = InMemoryBus(clock_ns=clock)
    holder: dict[str, Monitor] = {}
    secrets: dict[str, str] = {}

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        services = app.state.services
        with unit_of_work(services.sessions) as s:
            for op in ("op-a", "op-b"):
                operators.create_operator(s, id=op, name=op)
            _, secrets["authority"] = keys.create_api_key(s, role="authority")
            _, secrets["op-b"] = keys.create_api_key(s, role="operator", operator_id="op-b")
            vehicles.create_vehicle(s, id="uav-1", operator_id="op-a", kind="uav", r_m=5, l=5, v_m=10, b=3, v_b=3)
            vehicles.create_vehicle(s, id="balloon-1", operator_id="op-a", kind="obstacle", r_o=10, v_o=5)
            for vid in ("uav-1", "balloon-1"):
                links.declare_link(s, vehicle_id=vid, source="t", T_s=0.1, tau_dm=1, theta_m=0.1, b_o=1, v_bo=1)
            certification.certify_pair(
                s,
                ownship_id="uav-1",
                obstacle_id="balloon-1",
                issued_by="t",
                validity=dt.timedelta(days=1),
            )
        cfg = ServiceConfig(AIR, FRAME, state_file=tmp_path / "open.json")
        mon = Monitor(
            MonitorEngine(MonitorConfig(min_dwell_s=0)), bus, SqlRegistry(services.sessions), cfg, clock_ns=clock
        )
        clock.now = time.time_ns()
        mon.start(thread=False)
        app.state.monitor = holder["m"] = mon
        yield
        mon.stop()

    settings = Settings(data_dir=tmp_path, database_url=None)
    app = create_app(settings, components=[Component("monitor", lifespan, (build_router(),))])
    with TestClient(app) as client:
        yield client, secrets, holder["m"], bus, clock


def test_conflicts_history_and_metrics(tmp_path: Path) -> None:
    with started(tmp_path) as (client, secrets, mon, bus, clock):
        auth = {"Authorization": f"Bearer {secrets['authority']}"}
        assert client.get("/v1/conflicts").status_code == 401
        for vid, east in (("uav-1", 0.0), ("balloon-1", 12.0)):
            bus.publisher(wkeys.state_key(AIR, "op-a", vid)).put(encode(state(vid, 0, clock.now, east)))
        clock.now += S // 100
        mon.step()
        conflicts = client.get("/v1/conflicts", headers=auth).json()
        assert [(c["kind"], c["ownship_id"], c["obstacle_id"]) for c in conflicts] == [
            ("violation", "uav-1", "balloon-1")
        ]
        page = client.get("/v1/alerts?after=-1&limit=10", headers=auth).json()
        assert [a["kind"] for a in page["items"]] == ["violation"] and page["next_after"] == 0
        assert client.get("/v1/alerts?after=0", headers=auth).json()["items"] == []
        # operator b owns neither vehicle: sees nothing
        other = {"Authorization": f"Bearer {secrets['op-b']}"}
        assert client.get("/v1/conflicts", headers=other).json() == []
        assert client.get("/metrics").status_code == 401
        resp = client.get("/metrics", headers=other)
        assert resp.headers["content-type"].startswith("text/plain; version=0.0.4")
        assert sample(resp.text, "utm_monitor_cycles_total") == 1
        assert types(resp.text)["utm_monitor_cycle_seconds"] == "histogram"
        assert sample(resp.text, "utm_monitor_alerts_total", kind="violation") == 1
        om = client.get("/metrics", headers={**other, "Accept": "application/openmetrics-text; version=1.0.0"})
        assert om.headers["content-type"].startswith("application/openmetrics-text")
        assert om.text.endswith("# EOF\n") and "utm_monitor_cycles_total 1.0" in om.text


def test_alert_stream_delivers_new_alerts(tmp_path: Path) -> None:
    with started(tmp_path) as (client, secrets, mon, bus, clock):
        auth = {"Authorization": f"Bearer {secrets['authority']}"}
        with client.stream("GET", "/v1/alerts/stream", headers=auth) as resp:
            lines = resp.iter_lines()
            assert next(lines).startswith(": utm alert stream")
            for vid, east in (("uav-1", 0.0), ("balloon-1", 12.0)):
                bus.publisher(wkeys.state_key(AIR, "op-a", vid)).put(encode(state(vid, 0, clock.now, east)))
            clock.now += S // 100
            mon.step()
            got = [line for line in (next(lines) for _ in range(4)) if line]
        assert got[0] == "event: alert"
        assert json.loads(got[2].removeprefix("data: "))["kind"] == "violation"


MONITOR_ROUTES = ["/v1/conflicts", "/v1/alerts", "/v1/alerts/stream", "/metrics"]


def test_every_monitor_route_is_covered_by_the_401_table() -> None:
    router_paths = sorted(r.path for r in build_router().routes)  # type: ignore[attr-defined]
    assert router_paths == sorted(MONITOR_ROUTES)


def test_every_monitor_route_needs_a_valid_key(tmp_path: Path) -> None:
    with started(tmp_path) as (client, _secrets, _mon, _bus, _clock):
        for path in MONITOR_ROUTES:
            for headers in ({}, {"Authorization": "Bearer utm_not-a-key"}, {"Authorization": "Basic dXNlcjpwdw=="}):
                r = client.get(path, headers=headers)
                assert r.status_code == 401, (path, headers, r.status_code)
                assert r.headers["content-type"].startswith("application/problem+json")


def test_an_operator_sees_no_alert_of_pairs_it_does_not_own(tmp_path: Path) -> None:
    """Every role may read the monitor (no 403); an operator's view is cut to its own vehicles."""
    with started(tmp_path) as (client, secrets, mon, bus, clock):
        for vid, east in (("uav-1", 0.0), ("balloon-1", 12.0)):
            bus.publisher(wkeys.state_key(AIR, "op-a", vid)).put(encode(state(vid, 0, clock.now, east)))
        clock.now += S // 100
        mon.step()
        authority = {"Authorization": f"Bearer {secrets['authority']}"}
        other = {"Authorization": f"Bearer {secrets['op-b']}"}
        assert [a["kind"] for a in client.get("/v1/alerts?after=-1", headers=authority).json()["items"]] == [
            "violation"
        ]
        assert client.get("/v1/alerts?after=-1", headers=other).json()["items"] == []
