"""Fixtures of the page's tests: the real app (SQLite registry, keys per role), a monitor over the bus twin."""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import time
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketTestSession

from utm.api import Component, create_app
from utm.monitor import MonitorConfig, MonitorEngine
from utm.monitor.registry_source import SqlRegistry
from utm.monitor.service import Monitor, ServiceConfig
from utm.registry import certification, keys, links, operators, vehicles
from utm.registry.db import unit_of_work
from utm.settings import Settings
from utm.transport import InMemoryBus
from utm.web import web_component
from utm.wire import VehicleState, encode
from utm.wire import keys as wkeys
from utm.wire.geodesy import EnuFrame

AIR = "web-test"
FRAME = EnuFrame(47.0, 8.0, 500.0)
S = 1_000_000_000
ROLES = ("admin", "authority", "auditor", "operator_a", "operator_b")


class Clock:
    def __init__(self) -> None:
        self.now = time.time_ns()

    def __call__(self) -> int:
        return self.now


def state(vid: str, seq: int, t: int, east: float, v_east: float = 0.0) -> VehicleState:
    lat, lon, alt = FRAME.to_geodetic(np.array([[east, 0.0, 100.0]]))
    return VehicleState(vid, seq, t, float(lat[0]), float(lon[0]), float(alt[0]), v_east, 0.0, 0.0)


@dataclass
class Page:
    """The started app, a key per role, the monitor (stepped by hand) and its bus and clock."""

    client: TestClient
    secrets: dict[str, str]
    monitor: Monitor | None
    bus: InMemoryBus
    clock: Clock
    settings: Settings
    cert_r_s: float = float("nan")
    """r_s of the seeded certificate uav-1 <- balloon-1 (the registry's default formula)."""

    def auth(self, role: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.secrets[role]}"}

    def fly(self, positions: dict[str, float], seq: int = 0) -> None:
        """Publish one broadcast per vehicle at ``east`` (m) and run one monitor cycle."""
        assert self.monitor is not None
        for vid, east in positions.items():
            self.bus.publisher(wkeys.state_key(AIR, "op-a", vid)).put(encode(state(vid, seq, self.clock.now, east)))
        self.clock.now += S // 10  # one monitor period: the picture tap builds one picture per period
        self.monitor.step()


def _seed(app: FastAPI, secrets: dict[str, str]) -> float:
    with unit_of_work(app.state.services.sessions) as s:
        for op in ("op-a", "op-b"):
            operators.create_operator(s, id=op, name=op)
        for role in ("admin", "authority", "auditor"):
            _, secrets[role] = keys.create_api_key(s, role=role)
        _, secrets["operator_a"] = keys.create_api_key(s, role="operator", operator_id="op-a")
        _, secrets["operator_b"] = keys.create_api_key(s, role="operator", operator_id="op-b")
        vehicles.create_vehicle(s, id="uav-1", operator_id="op-a", kind="uav", r_m=5, l=5, v_m=10, b=3, v_b=3)
        vehicles.create_vehicle(s, id="balloon-1", operator_id="op-a", kind="obstacle", r_o=10, v_o=5)
        for vid in ("uav-1", "balloon-1"):
            links.declare_link(s, vehicle_id=vid, source="t", T_s=0.1, tau_dm=1, theta_m=0.1, b_o=1, v_bo=1)
        cert = certification.certify_pair(
            s, ownship_id="uav-1", obstacle_id="balloon-1", issued_by="t", validity=dt.timedelta(days=1)
        )
        return float(cert.r_s)


@contextlib.contextmanager
def started(tmp_path: Path, *, with_monitor: bool = True, principal_cache_ttl: float = 5.0) -> Iterator[Page]:
    clock = Clock()
    bus = InMemoryBus(clock_ns=clock)
    holder: dict[str, Monitor] = {}
    secrets: dict[str, str] = {}
    seeded: dict[str, float] = {}

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        seeded["r_s"] = _seed(app, secrets)
        clock.now = time.time_ns()  # after the certificate was issued, so it is in force
        if not with_monitor:
            yield
            return
        cfg = ServiceConfig(AIR, FRAME, state_file=tmp_path / "open.json")
        mon = Monitor(
            MonitorEngine(MonitorConfig(min_dwell_s=0, threshold="fixed")),  # the page shows radius = r_s + r_o
            bus,
            SqlRegistry(app.state.services.sessions),
            cfg,
            clock_ns=clock,
        )
        mon.start(thread=False)
        app.state.monitor = holder["m"] = mon
        yield
        mon.stop()

    settings = Settings(data_dir=tmp_path, database_url=None)
    app = create_app(
        settings,
        components=[Component("monitor", lifespan), web_component(settings)],
        principal_cache_ttl=principal_cache_ttl,
    )
    with TestClient(app) as client:
        yield Page(client, secrets, holder.get("m"), bus, clock, settings, seeded.get("r_s", float("nan")))


@pytest.fixture
def page(tmp_path: Path) -> Iterator[Page]:
    with started(tmp_path) as p:
        yield p


def receive_until(ws: WebSocketTestSession, done: Callable[[list[Any]], bool], *, max_messages: int = 60) -> list[Any]:
    """Messages (JSON dicts, or bytes for frames) until ``done(messages)`` holds; fails after ``max_messages``."""
    got: list[Any] = []
    for _ in range(max_messages):
        msg = ws.receive()
        if msg.get("type") == "websocket.close":
            got.append({"type": "closed", "code": msg.get("code")})
        elif msg.get("bytes") is not None:
            got.append(msg["bytes"])
        else:
            got.append(json.loads(msg["text"]))
        if done(got):
            return got
    raise AssertionError(f"condition not reached in {max_messages} messages: {got[-5:]}")


def of_type(messages: list[Any], kind: str) -> list[dict[str, Any]]:
    return [m for m in messages if isinstance(m, dict) and m.get("type") == kind]
