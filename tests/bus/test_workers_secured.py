"""Monitor workers on the secured bus: TLS, mutual TLS and the generated ACL (v3 inputs, worker tokens).

Two ``utm monitor --worker`` processes with the service credential (no
``--dev``) and an operator's identity putting v3 states through ``utm router
--bus``: the workers must see each other's liveliness tokens through the ACL
(otherwise each would own every region and every alert would go out twice),
the operator's tiled states must reach them, and each directed pair's alert
must be published exactly once.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.bus.secured import client_config, issue, running_router
from utm.bus.deployment import BusDir
from utm.registry import operators
from utm.registry.db import create_engine_for, session_factory, unit_of_work
from utm.transport import ZenohBus, open_session
from utm.wire import VehicleState, decode_alert, encode, keys
from utm.wire.tiles import tile_of

pytestmark = [pytest.mark.integration, pytest.mark.slow]

UTM = str(Path(sys.executable).with_name("utm"))


def test_workers_through_the_acl_publish_each_pair_once(tmp_path: Path, bus: BusDir, sqlite_registry_url: str) -> None:
    url = sqlite_registry_url  # SQLite only: the registry is not what this test is about
    engine = create_engine_for(url)
    factory = session_factory(engine)
    with unit_of_work(factory) as s:
        operators.create_operator(s, id="opA", name="Operator opA")
    service = issue(bus, factory, "service")
    owner = issue(bus, factory, "operator", "opA")
    engine.dispose()
    with running_router(bus, url, tmp_path) as router:
        env = {
            **os.environ,
            "UTM_DATA_DIR": str(tmp_path),
            "UTM_AIRSPACE_LAT0": "47.0",
            "UTM_AIRSPACE_LON0": "8.0",
            "UTM_AIRSPACE_ALT0": "0",
            "UTM_BUS_CREDENTIAL": str(service.path),
            "UTM_MONITOR_AIRSPACE_RANGE_M": "10000",
        }
        env.pop("UTM_BUS_DEV", None)
        cmd = [UTM, "monitor", "--registry-url", url, "--connect", router.endpoint, "--mode", "client"]
        cmd += ["--airspace", "zrh", "--period", "0.1", "--for", "60"]
        logs = [(tmp_path / f"w{k}.log").open("wb") for k in (1, 2)]
        procs = [
            subprocess.Popen([*cmd, "--worker", f"w{k}"], env=env, stdout=logs[k - 1], stderr=subprocess.STDOUT)
            for k in (1, 2)
        ]
        try:
            with (
                open_session(client_config(router.endpoint, service)) as watch,  # type: ignore[arg-type]
                open_session(client_config(router.endpoint, owner)) as op,  # type: ignore[arg-type]
            ):
                alerts = ZenohBus(watch).subscribe(keys.alerts_all("zrh"))
                deadline = time.monotonic() + 90
                tokens: set[str] = set()
                while time.monotonic() < deadline and tokens != {"w1", "w2"}:
                    assert all(p.poll() is None for p in procs), [log.name for log in logs]
                    replies = watch.liveliness().get(keys.workers_all("zrh"))
                    tokens = {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok}
                    time.sleep(0.3)
                assert tokens == {"w1", "w2"}, "the workers' tokens did not pass the ACL"
                time.sleep(1.5)  # each worker applies the live set at its next cycle, then subscribes
                lat, lon = 47.01, 8.02
                t = tile_of(lat, lon)
                pubs = {v: ZenohBus(op).publisher(keys.state_key_v3("zrh", "opA", t, v)) for v in ("a", "b")}
                got: list = []  # type: ignore[type-arg]
                seq = 0
                until = time.monotonic() + 60
                while time.monotonic() < until:
                    now = time.time_ns()
                    pubs["a"].put(encode(VehicleState("a", seq, now, lat, lon, 300.0, 0, 0, 0)))
                    pubs["b"].put(encode(VehicleState("b", seq, now, lat + 0.0001, lon, 300.0, 0, 0, 0)))
                    seq += 1
                    time.sleep(0.1)
                    got += [decode_alert(s.payload) for s in alerts.drain()]
                    if {(a.ownship_id, a.obstacle_id) for a in got} >= {("a", "b"), ("b", "a")}:
                        break
                for _ in range(15):  # 1.5 s more: a second worker's copy would arrive within a cycle or two
                    time.sleep(0.1)
                    got += [decode_alert(s.payload) for s in alerts.drain()]
            pairs = sorted((a.kind, a.ownship_id, a.obstacle_id) for a in got)
            assert pairs == [("uncertified", "a", "b"), ("uncertified", "b", "a")], pairs
        finally:
            for p in procs:
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            for p in procs:
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=10)
            for log in logs:
                log.close()
        for k in (1, 2):
            assert "Traceback" not in (tmp_path / f"w{k}.log").read_text()
