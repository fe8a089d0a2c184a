"""End to end over real Zenoh on loopback: the paper's Table I cases B and C through the embedded service.

The app (registry on SQLite + the monitor component with its own Zenoh peer
listening on loopback) is started in-process; vehicles, links and
certificates are created through the REST API; the paper's one-obstacle
scenario (``sim_agents``, cases B and C side by side, C 5 km east) is flown
in real time and each delivered packet (after the simulated delay and loss)
is published on its state key by a second Zenoh peer; a third peer listens
to the alert keys.

What the monitor judges is what it receives: the obstacle's broadcast
**and the ownship's own broadcast**, both delayed by ``tau_d`` and thinned
by ``theta``, not the ownship's undelayed on-board estimate the paper's
``e_o`` uses.  So its ``||e_o||`` lags the on-board one by up to ``tau_d``;
see ``docs/monitor.md`` for what that does to the first violation time.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from sim_agents.engine import Engine
from sim_agents.scenario import load_scenario
from utm.api import create_app
from utm.loopback import free_port
from utm.monitor.api import monitor_component
from utm.monitor.settings import MonitorSettings
from utm.registry import keys as key_repo
from utm.registry import operators
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.settings import Settings
from utm.transport import Delivery, ZenohBus, build_config, open_session, wait_for_subscribers
from utm.wire import VehicleState, decode_alert, encode, keys
from utm.wire.geodesy import EnuFrame

pytestmark = [pytest.mark.integration, pytest.mark.slow]

AIR = "paper"
DURATION_S = 14.0  # the obstacle passes at t = 8 s; the paper's case C violation is near 11.25 s
OFFSET_C = np.array([5000.0, 0.0, 0.0])
TABLE_I = {
    "B": {"b": 3.0, "v_b": 3.0, "b_o": 1.0, "v_bo": 1.0, "tau_d": 1.0, "theta": 0.10},
    "C": {"b": 5.0, "v_b": 6.0, "b_o": 2.0, "v_bo": 5.0, "tau_d": 2.0, "theta": 0.20},
}


def seed_admin(settings: Settings) -> str:
    engine = create_engine_for(settings.resolved_database_url())
    upgrade_to_head(engine)
    with unit_of_work(session_factory(engine)) as s:
        operators.create_operator(s, id="paper-lab", name="Paper lab")
        _, secret = key_repo.create_api_key(s, role="admin", label="test")
    engine.dispose()
    return secret


def register_case(client: TestClient, auth: dict[str, str], case: str) -> dict[str, object]:
    """UAV and obstacle of ``case`` with the paper's parameters, their links, and the certificate, via REST."""
    p = TABLE_I[case]
    uav, obs = f"uav-{case}", f"obstacle-{case}"
    for vid, body, link in (
        (
            uav,
            {"kind": "uav", "r_m": 5.0, "l": 5.0, "v_m": 10.0, "b": p["b"], "v_b": p["v_b"]},
            {"b_o": p["b"], "v_bo": p["v_b"]},
        ),
        (obs, {"kind": "obstacle", "r_o": 10.0, "v_o": 5.0}, {"b_o": p["b_o"], "v_bo": p["v_bo"]}),
    ):
        r = client.post("/v1/vehicles", json={"id": vid, "operator_id": "paper-lab", **body}, headers=auth)
        assert r.status_code == 201, r.text
        link_body = {"T_s": 0.01, "tau_dm": p["tau_d"], "theta_m": p["theta"], **link}
        r = client.post(f"/v1/vehicles/{vid}/links", json=link_body, headers=auth)
        assert r.status_code == 201, r.text
    # the paper's Theorem 2 (formula 1), judged by the monitor against its fixed r_s + r_o (see the fixture)
    body = {"ownship_id": uav, "obstacle_id": obs, "formula": "quan-fu-cai-2022/theorem-2"}
    r = client.post("/v1/certifications", json=body, headers=auth)
    assert r.status_code == 201, r.text
    cert: dict[str, object] = r.json()["certificates"][0]
    return cert


def fly(case: str, frame: EnuFrame, endpoint: str, start_ns: int, stop: threading.Event) -> None:
    """Publish every delivered packet of ``case`` at its (scaled-to-wall-clock) delivery time."""
    spec = load_scenario("paper_one_obstacle", case=case)
    spec = dataclasses.replace(spec, duration=DURATION_S)
    ids = [f"{v.id}-{case}" for v in spec.vehicles]
    offset = OFFSET_C if case == "C" else np.zeros(3)
    with open_session(build_config(connect=[endpoint])) as session:
        bus = ZenohBus(session)
        pubs = {vid: bus.publisher(keys.state_key(AIR, "paper-lab", vid), Delivery.MONITORED) for vid in ids}
        for pub in pubs.values():
            assert wait_for_subscribers(pub, 10.0)
        for out in Engine(spec).stream():
            if stop.is_set():
                return
            d = out.delivered
            if len(d) == 0:
                continue
            due = start_ns + out.t_ns
            lag = (due - time.time_ns()) / 1e9
            if lag > 0:
                time.sleep(lag)
            pos = d.p_hat + offset
            lat, lon, alt = frame.to_geodetic(pos)
            vel = frame.velocity_from_enu(lat, lon, d.v)
            for k in range(len(d)):
                vid = ids[int(d.sender[k])]
                st = VehicleState(
                    vid,
                    int(d.seq[k]),
                    start_ns + int(d.send_ns[k]),
                    float(lat[k]),
                    float(lon[k]),
                    float(alt[k]),
                    float(vel[k, 0]),
                    float(vel[k, 1]),
                    float(vel[k, 2]),
                )
                pubs[vid].put(encode(st, validate=False))


@pytest.fixture
def service(tmp_path: Path) -> Iterator[tuple[TestClient, dict[str, str], Settings, str]]:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    spec = load_scenario("paper_one_obstacle", case="B")
    settings = Settings(
        data_dir=tmp_path,
        database_url=None,
        zenoh_listen=[endpoint],
        airspace=AIR,
        airspace_lat0=spec.airspace.lat0,
        airspace_lon0=spec.airspace.lon0,
        airspace_alt0=spec.airspace.alt0,
    )
    secret = seed_admin(settings)
    msettings = MonitorSettings(
        threshold="fixed", period_s=0.05, link_check_s=0.5, reload_s=0.5, state_file=tmp_path / "open.json"
    )
    app = create_app(settings, components=[monitor_component(settings, msettings)])
    with TestClient(app) as client:
        yield client, {"Authorization": f"Bearer {secret}"}, settings, endpoint


def test_case_b_no_violation_case_c_violation(service: tuple[TestClient, dict[str, str], Settings, str]) -> None:
    client, auth, settings, endpoint = service
    certs = {case: register_case(client, auth, case) for case in ("B", "C")}
    assert abs(float(certs["B"]["r_s"]) - 14.30) < 0.01  # type: ignore[arg-type]
    assert abs(float(certs["C"]["r_s"]) - 22.31) < 0.01  # type: ignore[arg-type]
    time.sleep(1.0)  # the monitor reloads the registry every 0.5 s
    frame = EnuFrame(settings.airspace_lat0, settings.airspace_lon0, settings.airspace_alt0)
    alerts = []
    stop = threading.Event()
    with (
        open_session(build_config(connect=[endpoint])) as session,
        ZenohBus(session).subscribe(keys.alerts_all(AIR)) as sub,
    ):
        start_ns = time.time_ns() + 2 * 10**9
        threads = [threading.Thread(target=fly, args=(c, frame, endpoint, start_ns, stop)) for c in ("B", "C")]
        for t in threads:
            t.start()
        try:
            for t in threads:
                t.join(timeout=DURATION_S + 30)
        finally:
            stop.set()
        time.sleep(0.5)
        alerts = [decode_alert(s.payload) for s in sub.drain()]
    by_pair: dict[tuple[str, str | None], list[tuple[float, str, float | None]]] = {}
    for a in alerts:
        t = (a.eval_time_ns - start_ns) / 1e9
        by_pair.setdefault((a.ownship_id, a.obstacle_id), []).append((round(t, 2), a.kind, a.e_o_norm))
        if a.kind == "assumption_violated":
            print(a.ownship_id, a.assumption, a.measured, a.certified, a.detail)
    b = by_pair.get(("uav-B", "obstacle-B"), [])
    c = by_pair.get(("uav-C", "obstacle-C"), [])
    print("case B:", b)
    print("case C:", c)
    assert all(kind != "violation" for _, kind, _ in b), b
    violations = [t for t, kind, _ in c if kind == "violation"]
    assert violations, c
    v = next(a for a in alerts if a.kind == "violation" and a.ownship_id == "uav-C")
    assert v.certificate_id == certs["C"]["id"] and v.radius is not None
    assert abs(v.radius - float(certs["C"]["r_s_plus_r_o"])) < 1e-9  # type: ignore[arg-type]
    # the REST view agrees with what went out on Zenoh
    history = client.get("/v1/alerts?limit=1000", headers=auth).json()["items"]
    assert {h["alert_id"] for h in history} >= {a.alert_id for a in alerts}
