"""A real ``utm record`` process over real Zenoh on loopback: ``kill -9`` mid-run, then ``utm audit recover``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from tests.transport.loopback import free_port
from utm.transport import Delivery, ZenohBus, build_config, open_session, wait_for_subscribers
from utm.wire import VehicleState, encode, keys

REPO = Path(__file__).resolve().parents[2]
UTM = [sys.executable, "-c", "from utm.cli import main; main()"]
AIR = "crash"
FLUSH_S = 0.5


def _utm(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*UTM, *args], cwd=REPO, capture_output=True, text=True, timeout=timeout)


@pytest.mark.integration
@pytest.mark.slow  # five CLI processes: about 15 s
def test_kill_9_of_utm_record_then_recover_report(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out_dir = tmp_path / "rec"
    args = ["record", "--out", str(out_dir), "--airspace", AIR, "--listen", endpoint, "--dev"]
    args += ["--flush-interval", str(FLUSH_S), "--scene-hz", "0", "--for", "60"]
    child = subprocess.Popen([*UTM, *args], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    sent: list[int] = []
    try:
        with open_session(build_config(mode="peer", connect=[endpoint])) as session:
            pub = ZenohBus(session).publisher(keys.state_key(AIR, "op", "v1"), Delivery.MONITORED)
            assert wait_for_subscribers(pub, 20.0), "utm record did not subscribe"
            t_end = time.monotonic() + 2.5
            seq = 0
            while time.monotonic() < t_end:
                now = time.time_ns()
                pub.put(encode(VehicleState("v1", seq, now, 47.0, 8.0, 400.0, 1.0, 0.0, 0.0), validate=False))
                sent.append(now)
                seq += 1
                time.sleep(0.004)
            killed_at = time.time_ns()
            os.kill(child.pid, signal.SIGKILL)
            child.wait(10)
            pub.close()
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)
        if child.stderr is not None:
            child.stderr.close()
    assert child.returncode == -signal.SIGKILL
    [cut] = list(out_dir.glob("*.mcap"))
    fixed = tmp_path / "fixed.mcap"
    done = _utm("audit", "recover", str(cut), "-o", str(fixed))
    assert done.returncode == 0, done.stderr
    assert "recovered" in done.stdout and "cut:" in done.stdout
    with open(fixed, "rb") as f:
        states = [
            (m.log_time, json.loads(m.data)["seq"])
            for _, c, m in make_reader(f).iter_messages()
            if c.topic == keys.state_key(AIR, "op", "v1")
        ]
    seqs = [s for _, s in states]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # nothing missing up to the last flush
    lost_s = (killed_at - states[-1][0]) / 1e9
    assert lost_s <= FLUSH_S + 0.5, f"lost the last {lost_s:.3f} s, flush interval {FLUSH_S} s"
    assert len(seqs) > 0.5 * len(sent)
    report = _utm("audit", "report", str(fixed), "--json", str(tmp_path / "r.json"))
    assert report.returncode == 0, report.stderr
    doc = json.loads((tmp_path / "r.json").read_text())
    [b] = doc["broadcasters"]
    assert b["vehicle_id"] == "v1" and b["samples"] == len(seqs) and b["loss_rate"] == 0.0
    replay = _utm("audit", "replay", str(fixed))  # standalone: no clock records, so cycles on a grid; no alerts here
    assert replay.returncode == 0 and "replay (approximate)" in replay.stdout, replay.stdout + replay.stderr
    assert _utm("audit", "report", str(cut)).returncode == 2  # the cut file itself: refused, with the way out
