"""``utm monitor`` as its own process against a registry file and a Zenoh endpoint."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.monitor.test_paper_zenoh import free_port
from utm.registry.db import create_engine_for, upgrade_to_head
from utm.transport import ZenohBus, build_config, open_session, wait_for_subscribers
from utm.wire import VehicleState, decode_alert, encode, keys

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_standalone_monitor_flags_unregistered_vehicles(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'registry.sqlite3'}"
    engine = create_engine_for(url)
    upgrade_to_head(engine)
    engine.dispose()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {
        **os.environ,
        "UTM_DATA_DIR": str(tmp_path),
        "UTM_AIRSPACE_LAT0": "47.0",
        "UTM_AIRSPACE_LON0": "8.0",
        "UTM_BUS_DEV": "1",
    }
    cmd = [
        str(Path(sys.executable).with_name("utm")),
        "monitor",
        "--registry-url",
        url,
        "--listen",
        endpoint,
        "--airspace",
        "cli-test",
        "--period",
        "0.05",
        "--for",
        "120",  # an upper bound only: stopped by SIGINT below once the alert is seen (a loaded machine starts slowly)
    ]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        time.sleep(1.5)
        with open_session(build_config(connect=[endpoint])) as session:
            bus = ZenohBus(session)
            with bus.subscribe(keys.alerts_all("cli-test")) as alerts:
                pubs = {v: bus.publisher(keys.state_key("cli-test", "op", v)) for v in ("a", "b")}
                for pub in pubs.values():
                    assert wait_for_subscribers(pub, 30.0)
                got = []
                deadline = time.monotonic() + 15
                seq = 0
                while not got and time.monotonic() < deadline:
                    t = time.time_ns()
                    pubs["a"].put(encode(VehicleState("a", seq, t, 47.0, 8.0, 500.0, 0, 0, 0)))
                    pubs["b"].put(encode(VehicleState("b", seq, t, 47.0001, 8.0, 500.0, 0, 0, 0)))  # ~11 m
                    seq += 1
                    time.sleep(0.1)
                    got = [decode_alert(s.payload) for s in alerts.drain()]
        assert {(a.kind, a.ownship_id, a.obstacle_id) for a in got} >= {("uncertified", "a", "b")}
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert "monitor stopped after" in out
