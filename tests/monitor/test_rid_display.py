"""The InterUSS RID observation interface on the monitor's tracks, in the real app (monitor thread, SQLite).

Round trip: InterUSS's Zurich record goes in through the RID bridge onto the bus the monitor listens to;
``/rid/observation/display_data`` must give back what went in (position, track, speed, vertical speed,
time stamp) in the observation API's own models (``uas_standards``).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import math
import threading
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from implicitdict import ImplicitDict
from uas_standards.interuss.automated_testing.rid.v1 import observation as obs

from utm.api import Component, create_app
from utm.bridge.publish import StatePublisher
from utm.bridge.rid import RidDecoder
from utm.bridge.rid_source import read_recording, run_bridge
from utm.monitor import MonitorConfig, MonitorEngine
from utm.monitor.registry_source import SqlRegistry
from utm.monitor.rid_display import PREFIX, build_rid_router
from utm.monitor.service import Monitor, ServiceConfig
from utm.registry import keys, operators
from utm.registry.db import unit_of_work
from utm.settings import Settings
from utm.transport import InMemoryBus
from utm.wire.datum import GeoidGridMissingError, load_geoid
from utm.wire.geodesy import EnuFrame

ZURICH = Path(__file__).resolve().parents[1] / "bridge" / "data" / "interuss" / "zurich.json"
AIR, OP = "zrh", "rid-uss"
FRAME = EnuFrame(47.3977, 8.5456, 500.0)
U_TURN = "rid-d22a1cef-a3e0-437f-92b5-44c1453f4068"
CIRCLE = "rid-b238e812-7282-49c4-8567-f15da4815430"
SMALL_U_TURN = "47.366,8.486,47.372,8.492"  # the U-turn only (diagonal < 2 km)


@contextlib.contextmanager
def served(tmp_path: Path) -> Iterator[tuple[TestClient, dict[str, str], InMemoryBus]]:
    bus = InMemoryBus()
    secrets: dict[str, str] = {}

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        services = app.state.services
        with unit_of_work(services.sessions) as s:
            operators.create_operator(s, id=OP, name=OP)
            _, secrets["operator"] = keys.create_api_key(s, role="operator", operator_id=OP)
        cfg = ServiceConfig(AIR, FRAME, period_s=0.05, state_file=tmp_path / "open.json")
        mon = Monitor(MonitorEngine(MonitorConfig()), bus, SqlRegistry(services.sessions), cfg)
        mon.start()
        app.state.monitor = mon
        yield
        mon.stop()

    app = create_app(
        Settings(data_dir=tmp_path, database_url=None),
        components=[Component("monitor", lifespan, (build_rid_router(),))],
    )
    with TestClient(app) as client:
        yield client, secrets, bus


def _last_states() -> dict[str, dict[str, Any]]:
    rec = json.loads(ZURICH.read_text())["flights"]
    return {"rid-" + f["flight_details"]["id"]: f["states"][-1] for f in rec}


def _feed(bus: InMemoryBus) -> int:
    """Bridge the record onto ``bus``, shifted so that its last state was sent just now; returns the shift."""
    last = max(dt.datetime.fromisoformat(s["timestamp"]).timestamp() for s in _last_states().values())
    shift = time.time_ns() - int(last * 1e9) - 50_000_000
    with StatePublisher(bus, airspace=AIR, operator_id=OP) as pub:
        run_bridge(read_recording(ZURICH), pub, threading.Event(), decoder=RidDecoder(shift_ns=shift))
        assert pub.published == 30
    return shift


def _display(client: TestClient, auth: dict[str, str], view: str, want: int) -> dict[str, Any]:
    deadline = time.monotonic() + 20
    while True:
        r = client.get(f"{PREFIX}/display_data", params={"view": view}, headers=auth)
        assert r.status_code == 200, r.text
        doc = r.json()
        n = len(doc["flights"]) + sum(c["number_of_flights"] for c in doc["clusters"])
        if n >= want or time.monotonic() > deadline:
            return doc
        time.sleep(0.05)


def test_display_data_gives_back_what_the_rid_bridge_put_in(tmp_path: Path) -> None:
    with served(tmp_path) as (client, secrets, bus):
        auth = {"Authorization": f"Bearer {secrets['operator']}"}
        shift = _feed(bus)
        doc = _display(client, auth, SMALL_U_TURN, 1)
        parsed = ImplicitDict.parse(doc, obs.GetDisplayDataResponse)  # the observation API's own model
        assert [f.id for f in parsed.flights] == [U_TURN]
        flight = parsed.flights[0]
        raw = _last_states()[U_TURN]
        pos = flight.most_recent_position
        assert pos.lat == pytest.approx(raw["position"]["lat"], abs=1e-9)
        assert pos.lng == pytest.approx(raw["position"]["lng"], abs=1e-9)
        assert pos.alt == pytest.approx(raw["position"]["alt"], abs=1e-3)
        try:
            n = load_geoid().height(pos.lat, pos.lng)
        except GeoidGridMissingError:
            assert "msl_alt" not in pos  # no grid, no MSL altitude: left out, not guessed
        else:
            assert pos.msl_alt.reference_datum == "EGM96"
            assert pos.msl_alt.meters == pytest.approx(pos.alt - n, abs=1e-6)
            assert 45 < n < 52  # EGM96 geoid height around Zurich is about 48 m
        cs = flight.current_state
        assert cs.track == pytest.approx(raw["track"], abs=1e-6)
        assert cs.speed == pytest.approx(raw["speed"], abs=1e-6)
        assert cs.vertical_speed == pytest.approx(raw["vertical_speed"], abs=1e-6)
        sent = dt.datetime.fromisoformat(raw["timestamp"]).timestamp() + shift / 1e9
        assert dt.datetime.fromisoformat(cs.timestamp.replace("Z", "+00:00")).timestamp() == pytest.approx(
            sent, abs=1e-5
        )
        assert cs.timestamp.endswith("Z") and flight.aircraft_type == "NotDeclared"

        details = client.get(f"{PREFIX}/display_data/{U_TURN}", headers=auth)
        assert details.status_code == 200
        d = ImplicitDict.parse(details.json(), obs.GetDetailsResponse)
        assert (d.uas.id, d.operator.id) == (U_TURN, OP)
        missing = client.get(f"{PREFIX}/display_data/rid-nobody", headers=auth)
        assert missing.status_code == 404 and missing.headers["content-type"].startswith("application/problem+json")


def test_large_views_show_clusters_and_too_large_or_bad_views_are_refused(tmp_path: Path) -> None:
    with served(tmp_path) as (client, secrets, bus):
        auth = {"Authorization": f"Bearer {secrets['operator']}"}
        _feed(bus)
        doc = _display(client, auth, "47.35,8.47,47.38,8.52", 2)  # ~4.7 km diagonal: over 2 km, clusters
        parsed = ImplicitDict.parse(doc, obs.GetDisplayDataResponse)
        assert parsed.flights == [] and sum(c.number_of_flights for c in parsed.clusters) == 2
        for c in parsed.clusters:
            lo, hi = c.corners
            assert lo.lat < hi.lat and lo.lng < hi.lng and c.area_sqm > 0
        for view in ("47.30,8.40,47.40,8.60", "1,2,3", "a,b,c,d", "91,0,92,0", "nan,8,47,9", "", "inf,0,0,0"):
            r = client.get(f"{PREFIX}/display_data", params={"view": view}, headers=auth)
            assert r.status_code == 422, (view, r.status_code, r.text)
            assert r.headers["content-type"].startswith("application/problem+json")
        assert client.get(f"{PREFIX}/display_data", headers=auth).status_code == 422  # view is required
        for path in (f"{PREFIX}/display_data?view=47.36,8.48,47.37,8.49", f"{PREFIX}/display_data/{CIRCLE}"):
            assert client.get(path).status_code == 401
            assert client.get(path, headers={"Authorization": "Bearer utm_not-a-key"}).status_code == 401


def test_track_of_a_hover_is_unknown_and_motion_round_trips() -> None:
    from utm.monitor.rid_display import _f3411_motion

    assert _f3411_motion(0.0, 0.0, 1.0) == (361.0, 0.0, 1.0)
    for track in (0.0, 45.0, 90.0, 179.0, 181.0, 270.0, 359.5):
        t, s, _ = _f3411_motion(5 * math.sin(math.radians(track)), 5 * math.cos(math.radians(track)), 0.0)
        assert (t, s) == pytest.approx((track, 5.0))
    assert _f3411_motion(300.0, 0.0, -80.0) == (90.0, 254.25, -62.0)
