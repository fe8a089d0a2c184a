"""A tiled deployment recorded by ``utm record``: the audit of its v3 inputs equals that of the same flight on v2.

Every part is its own process on 127.0.0.1: a router, a single ``utm monitor`` (airspace ``one``, v2
keys), a monitor worker (airspace ``tiled``, v3 keys: one batch per operator and tile) and one ``utm
record`` per airspace.  This test publishes the same head-on encounters on both key spaces at once, in
real time at 10 Hz (``tests/monitor/tiled_traffic.py``; unregistered vehicles, so the alerts are the
uncertified proximity's).  The tiled recording must hold the v3 inputs on their own topics, pass
``@mcap/core`` (the second MCAP implementation), give the same report findings as the v2 recording
(per pair the verdict, the re-evaluated ``min ||e_o||`` and the alert counts; per broadcaster the
samples, loss and interval) and replay through a fresh monitor like it.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path
from typing import Any

import h3
import pytest

from tests.audit.test_node_validate import NODE, _python_view, _validate, validator  # noqa: F401 (its fixture)
from tests.monitor.test_workers_zenoh import _wait_listening
from tests.monitor.tiled_traffic import OPERATOR, make_traffic, publications
from tests.processes import Processes, dev_env, sqlite_registry
from tests.transport.loopback import free_port
from utm.audit.replay import replay
from utm.audit.report import report_files
from utm.monitor.workers import airspace_regions
from utm.transport import ZenohBus, build_config, open_session, wait_for_subscribers
from utm.wire import keys
from utm.wire.geodesy import EnuFrame

pytestmark = [pytest.mark.integration, pytest.mark.slow]

FRAME = EnuFrame(47.0, 8.0, 0.0)
RANGE = 15_000.0
UTM = str(Path(sys.executable).with_name("utm"))
SECONDS = 6.0


def _findings(path: Path) -> dict[str, Any]:
    """What the audit concludes, without what depends on which process received when (delays, alert times)."""
    r = report_files([path])
    pairs = {
        (p.ownship_id, p.obstacle_id): (p.verdict, p.min_e_o, p.e_o_below_radius, p.alerts_by_kind, p.open_at_end)
        for p in r.pairs
    }
    links = {b.vehicle_id: (b.samples, b.loss_rate, b.interval_s, b.restarts) for b in r.broadcasters}
    return {"pairs": pairs, "broadcasters": links, "rejections": r.rejections_by_kind, "alerts": r.alerts_by_kind}


def test_a_tiled_flight_is_recorded_and_audited_as_on_v2(tmp_path: Path, request: pytest.FixtureRequest) -> None:
    url = sqlite_registry(tmp_path)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = dev_env(tmp_path, FRAME, UTM_MONITOR_AIRSPACE_RANGE_M=str(RANGE))
    # encounters within 10 km east and north of the origin: inside the monitors' 15 km, so that a replay with
    # the default configuration (a standalone recording holds none) judges the same states
    traffic = make_traffic(
        FRAME,
        t_meet=3.0,
        prefix="a",
        seed=1,
        speed=25.0,
        spread_m=10_000.0,
        certified=False,
        n_spread=6,
        border_edges=range(0),
    )
    client = ["--connect", endpoint, "--mode", "client", "--dev"]
    mon = ["monitor", "--registry-url", url, *client, "--period", "0.1", "--for", "60"]
    rec = ["record", *client, "--flush-interval", "0.2", "--scene-hz", "0", "--for", "60"]
    with Processes(tmp_path, env) as procs:
        router = procs.start("router", [UTM, "router", "--listen", endpoint, "--for", "90"])
        _wait_listening(int(endpoint.rsplit(":", 1)[1]), router)
        procs.start("one", [UTM, *mon, "--airspace", "one"])
        procs.start("w1", [UTM, *mon, "--airspace", "tiled", "--worker", "w1"])
        region = sorted(airspace_regions(FRAME, RANGE))[0]
        with open_session(build_config(connect=[endpoint], mode="client")) as session:
            bus = ZenohBus(session)
            pubs: dict[str, Any] = {}

            def pub(key: str) -> Any:
                if key not in pubs:
                    pubs[key] = bus.publisher(key)
                return pubs[key]

            def ready(*probes: str) -> None:
                for key in probes:
                    assert wait_for_subscribers(pub(key), 90.0), f"nobody subscribed to {key}"

            # the monitor and the worker first (the tiled recorder hears the worker's keys too), then each recorder
            # on a key only it hears
            tile = str(h3.cell_to_center_child(region, 8))
            ready(keys.batch_key("one", OPERATOR, "fleet"), keys.batch_key_v3("tiled", OPERATOR, tile, "fleet"))
            for air in ("one", "tiled"):
                procs.start(f"rec-{air}", [UTM, *rec, "--airspace", air, "--out", str(tmp_path / air)])
            ready(keys.truth_key("one", OPERATOR, "probe"), f"{keys.PREFIX}/{keys.V3}/tiled/probe")
            deadline = time.monotonic() + 60
            while not any(r.ok for r in session.liveliness().get(keys.workers_all("tiled"))):
                assert time.monotonic() < deadline, "no worker token"
                time.sleep(0.2)
            time.sleep(1.5)  # two cycles for the worker to apply its live set (a settle, not a check)
            t0 = time.monotonic()
            for k in range(int(SECONDS / 0.1)):
                t = k * 0.1
                for key, payload in publications("one", "tiled", traffic.states(t, k, time.time_ns())):
                    pub(key).put(payload)
                time.sleep(max(0.0, t0 + t + 0.1 - time.monotonic()))
            time.sleep(2.5)  # the last clears reach the recorders
        for name in ("rec-one", "rec-tiled"):
            assert procs.children[name].stop(timeout=30, sig=signal.SIGINT) == 0, procs.log(name)
    [one] = list((tmp_path / "one").glob("*.mcap"))
    [tiled] = list((tmp_path / "tiled").glob("*.mcap"))

    # the tiled inputs are on their v3 topics, one per operator and tile, nothing of them on v2
    topics = _python_view(tiled)
    v3 = {t: n for t, n in topics.items() if t.startswith(f"{keys.PREFIX}/{keys.V3}/tiled/batch/{OPERATOR}/")}
    assert len(v3) > 1 and sum(v3.values()) >= SECONDS / 0.1, topics
    assert not [t for t in topics if t.startswith("utm/v2/tiled/batch/")]

    # the second MCAP implementation reads the same topics and messages (where Node.js is installed)
    if NODE is not None:
        done = _validate(request.getfixturevalue("validator"), tiled)
        assert done.returncode == 0, done.stderr
        idx = json.loads(done.stdout)["indexed"]
        assert idx["byTopic"] == topics and idx["jsonErrors"] == 0
        names = {c["topic"]: c["schemaName"] for c in idx["channels"]}
        assert {names[t] for t in v3} == {"utm.v1.StateBatch"}

    # the same conclusions as the v2 flight, and not empty ones
    got, want = _findings(tiled), _findings(one)
    assert len(want["broadcasters"]) == 2 * len(traffic.encounters)
    assert any(kinds.get("uncertified") for *_, kinds, _ in want["pairs"].values()), want["pairs"]
    assert got == want

    # both replays read the v3 inputs: a fresh monitor raises the recorded alerts from them
    r_tiled, r_one = replay([tiled]), replay([one])
    assert r_one.ok and r_one.matched == r_one.recorded > 0, (r_one.missing, r_one.extra, r_one.notes)
    assert r_tiled.ok and r_tiled.matched == r_tiled.recorded > 0, (r_tiled.missing, r_tiled.extra, r_tiled.notes)
    assert r_tiled.samples == sum(v3.values())
