"""``utm monitor`` and ``utm record`` with ``--metrics-port``: their metrics scraped over HTTP while they run."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest

from tests.scrape import metrics_process, sample, scrape_until, types
from tests.transport.loopback import free_port
from utm.registry.db import create_engine_for, upgrade_to_head
from utm.transport import Delivery, ZenohBus, build_config, open_session, wait_for_subscribers
from utm.wire import VehicleState, encode, keys

pytestmark = pytest.mark.integration

UTM = str(Path(sys.executable).with_name("utm"))


def _feed(endpoint: str, air: str, n: int) -> None:
    """``n`` states of an unregistered vehicle and one malformed payload, on a peer connected to ``endpoint``."""
    with open_session(build_config(mode="peer", connect=[endpoint])) as session:
        pub = ZenohBus(session).publisher(keys.state_key(air, "op", "v1"), Delivery.MONITORED)
        assert wait_for_subscribers(pub, 20.0)
        for k in range(n):
            pub.put(encode(VehicleState("v1", k, time.time_ns(), 47.0, 8.0, 500.0, 0.0, 0.0, 0.0)))
        pub.put(b"{not json")
        pub.close()


def test_standalone_monitor_serves_its_metrics(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'registry.sqlite3'}"
    engine = create_engine_for(url)
    upgrade_to_head(engine)
    engine.dispose()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "UTM_DATA_DIR": str(tmp_path), "UTM_AIRSPACE_LAT0": "47.0", "UTM_AIRSPACE_LON0": "8.0"}
    cmd = [UTM, "monitor", "--registry-url", url, "--listen", endpoint, "--airspace", "mcli", "--dev"]
    cmd += ["--period", "0.05", "--for", "60", "--metrics-port", "0"]
    with metrics_process(cmd, env) as (proc, metrics_url, err):
        _feed(endpoint, "mcli", 5)
        text = scrape_until(
            metrics_url,
            lambda t: (
                sample(t, "utm_monitor_rejections_total", kind="unknown_vehicle") == 5
                and sample(t, "utm_monitor_rejections_total", kind="malformed") == 1
            ),
        )
    assert sample(text, "utm_monitor_rejections_total", kind="unknown_vehicle") == 5, "".join(err)
    assert sample(text, "utm_monitor_rejections_total", kind="malformed") == 1, text
    assert (sample(text, "utm_monitor_cycles_total") or 0) > 0
    assert types(text)["utm_monitor_cycle_seconds"] == "histogram"
    assert (sample(text, "process_resident_memory_bytes") or 0) > 0
    assert proc.returncode == 0, "".join(err)


def test_utm_record_serves_its_metrics(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cmd = [UTM, "record", "--out", str(tmp_path / "rec"), "--airspace", "rcli", "--listen", endpoint, "--dev"]
    cmd += ["--flush-interval", "0.1", "--scene-hz", "0", "--for", "60", "--metrics-port", "0"]
    with metrics_process(cmd) as (proc, metrics_url, err):
        _feed(endpoint, "rcli", 20)
        text = scrape_until(metrics_url, lambda t: sample(t, "utm_audit_written_total") == 21)
    assert sample(text, "utm_audit_written_total") == 21, "".join(err)  # the malformed payload is evidence too
    assert sample(text, "utm_audit_dropped_total") == 0 and sample(text, "utm_audit_failed") == 0
    assert sample(text, "utm_audit_files_total") == 1
    assert proc.returncode == 0, "".join(err)
    assert "written 21, dropped 0" in "".join(err)


def test_a_busy_metrics_port_is_refused_with_exit_2_and_nothing_recorded(tmp_path: Path) -> None:
    import socket

    from typer.testing import CliRunner

    from utm.cli.main import app

    with socket.create_server(("127.0.0.1", 0)) as busy:
        port = busy.getsockname()[1]
        out = tmp_path / "rec"
        args = ["record", "--out", str(out), "--airspace", "busy", "--listen", f"tcp/127.0.0.1:{free_port()}"]
        r = CliRunner().invoke(app, [*args, "--dev", "--for", "30", "--metrics-port", str(port)])
    assert r.exit_code == 2, r.output
    assert f"error: cannot serve metrics on 127.0.0.1:{port}" in r.stderr
    assert not out.exists() or not list(out.glob("*.mcap"))  # refused before the recorder opened a file
