"""The mirror attack of issue 13 against case C over real Zenoh, the attacker a separate OS process.

Case C of the paper is flown as in ``test_paper_zenoh.py`` (monitor in the embedded service, a Zenoh peer
on loopback, vehicles registered over REST under ``paper-lab``).  A second process
(``tests/monitor/mirror_attacker.py``) subscribes to the obstacle's state key and answers each broadcast
with the next sequence number and a position 3 km away:

- on the obstacle's own key (a dev bus without ACL): the plausibility gate refuses every forged state as
  ``implausible``, no real state is refused as a duplicate or replay, and case C's violation is raised;
- on another operator's key: every forged state is refused as ``foreign_operator``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from sim_agents.scenario import load_scenario
from tests.monitor.test_paper_zenoh import AIR, DURATION_S, fly, free_port, register_case, seed_admin
from utm.api import create_app
from utm.monitor.api import monitor_component
from utm.monitor.service import Monitor
from utm.monitor.settings import MonitorSettings
from utm.settings import Settings
from utm.transport import ZenohBus, build_config, open_session
from utm.wire import decode_alert, keys
from utm.wire.geodesy import EnuFrame

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
OWNER = "paper-lab"
OBSTACLE = "obstacle-C"


@pytest.fixture
def service(tmp_path: Path) -> Iterator[tuple[TestClient, dict[str, str], Settings, str]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    spec = load_scenario("paper_one_obstacle", case="C")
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
    msettings = MonitorSettings(threshold="fixed", period_s=0.05, link_check_s=0.5, reload_s=0.5)
    app = create_app(settings, components=[monitor_component(settings, msettings)])
    with TestClient(app) as client:
        yield client, {"Authorization": f"Bearer {secret}"}, settings, endpoint


def _attacker(endpoint: str, as_operator: str) -> subprocess.Popen[str]:
    cmd = [
        sys.executable,
        "-m",
        "tests.monitor.mirror_attacker",
        "--connect",
        endpoint,
        # a peer that listens: Zenoh's gossip tells the vehicles' peer where to reach it (peers do not route)
        "--listen",
        f"tcp/127.0.0.1:{free_port()}",
        "--airspace",
        AIR,
        "--operator",
        OWNER,
        "--vehicle",
        OBSTACLE,
        "--as-operator",
        as_operator,
        "--seconds",
        str(DURATION_S + 60),
    ]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    assert line == "ready", (line, proc.stderr.read() if proc.poll() is not None and proc.stderr else "")
    return proc


def _fly_case_c_under_attack(
    service: tuple[TestClient, dict[str, str], Settings, str], as_operator: str
) -> tuple[list[str], dict[str, object], Monitor]:
    client, auth, settings, endpoint = service
    register_case(client, auth, "C")
    time.sleep(1.0)  # the monitor reloads the registry every 0.5 s
    monitor: Monitor = client.app.state.monitor  # type: ignore[attr-defined]
    frame = EnuFrame(settings.airspace_lat0, settings.airspace_lon0, settings.airspace_alt0)
    attacker = _attacker(endpoint, as_operator)
    stop = threading.Event()
    try:
        with (
            open_session(build_config(connect=[endpoint])) as session,
            ZenohBus(session).subscribe(keys.alerts_all(AIR)) as sub,
        ):
            start_ns = time.time_ns() + 2 * 10**9
            flight = threading.Thread(target=fly, args=("C", frame, endpoint, start_ns, stop))
            flight.start()
            try:
                flight.join(timeout=DURATION_S + 60)
            finally:
                stop.set()
            # the attacker's last answers and the monitor's last cycles (BLOCK, reliable: nothing is lost)
            time.sleep(1.0)
            kinds = [a.kind for a in map(decode_alert, (s.payload for s in sub.drain())) if a.ownship_id == "uav-C"]
    finally:
        attacker.terminate()  # our own child, by pid
        out, err = attacker.communicate(timeout=30)
    assert out.strip(), err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["key"] == keys.state_key(AIR, as_operator, OBSTACLE), err
    return kinds, summary, monitor


def _counts(monitor: Monitor) -> dict[str, int]:
    return {k: int(v) for k, v in monitor.engine.counters.items()}


def test_the_mirror_attack_on_the_owners_own_key_gets_nothing_accepted(
    service: tuple[TestClient, dict[str, str], Settings, str],
) -> None:
    kinds, summary, monitor = _fly_case_c_under_attack(service, as_operator=OWNER)
    c = _counts(monitor)
    forged = int(summary["forged"])  # type: ignore[call-overload]
    assert forged > 500, summary  # ~0.8 x 100 Hz x 14 s of real obstacle broadcasts answered
    # every forged state reached the monitor and was refused before its sequence number counted ...
    assert c.get("implausible", 0) == forged, c
    # ... so not one real broadcast was refused as a duplicate or a replay, and the violation was raised
    assert c.get("duplicate", 0) == c.get("replayed", 0) == 0, c
    assert c.get("foreign_operator", 0) == 0, c
    assert "violation" in kinds, kinds
    row = monitor.engine.tracks.index_of(OBSTACLE)
    assert row is not None
    # the held obstacle track is the real one (within 100 m of case C's own course, never 3 km away)
    assert abs(float(monitor.engine.tracks.pos[row][0]) - 5000.0) < 1000.0


def test_the_mirror_attack_on_another_operators_key_is_refused_as_foreign(
    service: tuple[TestClient, dict[str, str], Settings, str],
) -> None:
    kinds, summary, monitor = _fly_case_c_under_attack(service, as_operator="intruder")
    c = _counts(monitor)
    forged = int(summary["forged"])  # type: ignore[call-overload]
    assert forged > 500, summary
    assert c.get("foreign_operator", 0) == forged, c
    assert c.get("implausible", 0) == c.get("duplicate", 0) == c.get("replayed", 0) == 0, c
    assert "violation" in kinds, kinds
