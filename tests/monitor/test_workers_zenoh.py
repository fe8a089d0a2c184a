"""One ``utm monitor`` against two ``utm monitor --worker`` processes over a real Zenoh router; one worker killed.

Every part is its own process on 127.0.0.1: a router (``utm router``), the
single monitor (airspace ``one``, v2 keys), workers ``w1`` and ``w2``
(airspace ``tiled``, v3 keys) and this test, which replays the same recorded
traffic on both key spaces in real time at 10 Hz and listens to both alert
streams.  The vehicles are unregistered, so the alerts are the uncertified
proximity's (100 m): they need no registry content and cross region borders.

- Phase A (encounters meeting at 4 s): their entries are compared with the
  single monitor's; at 4.5 s, while they are open, ``w2`` is killed
  (SIGKILL): every conflict open in ``w2``'s regions is announced again by
  ``w1`` (the gap from the kill is measured and must stay under 2 s) and later
  cleared by it.
- Phase B (encounters meeting at 10 s, after the takeover): ``w1`` alone
  raises exactly the single monitor's alerts.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import h3
import pytest

from tests.monitor.test_paper_zenoh import free_port
from tests.monitor.tiled_traffic import make_traffic, publications
from utm.monitor.workers import TileScope, airspace_regions, rendezvous_owner
from utm.registry.db import create_engine_for, upgrade_to_head
from utm.transport import ZenohBus, build_config, open_session, wait_for_subscribers
from utm.wire import decode_alert, keys
from utm.wire.geodesy import EnuFrame

pytestmark = [pytest.mark.integration, pytest.mark.slow]

FRAME = EnuFrame(47.0, 8.0, 0.0)
RANGE = 15_000.0
UTM = str(Path(sys.executable).with_name("utm"))


_LOGS: list[object] = []


def _start(cmd: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    out = log.open("wb")
    _LOGS.append(out)
    return subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)


def _wait_listening(port: int, proc: subprocess.Popen[bytes], timeout: float = 30.0) -> None:
    """Until the router accepts TCP connections on ``port`` (its start-up imports take seconds on a loaded machine)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the router exited"
        with socket.socket() as sock:
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise AssertionError(f"no router listening on {port} after {timeout} s")


def test_two_workers_match_one_monitor_and_survive_a_kill(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'registry.sqlite3'}"
    engine = create_engine_for(url)
    upgrade_to_head(engine)
    engine.dispose()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {
        **os.environ,
        "UTM_DATA_DIR": str(tmp_path),
        "UTM_AIRSPACE_LAT0": str(FRAME.lat0),
        "UTM_AIRSPACE_LON0": str(FRAME.lon0),
        "UTM_AIRSPACE_ALT0": "0",
        "UTM_BUS_DEV": "1",
        "UTM_MONITOR_TRACK_EXPIRY_S": "2",
        "UTM_MONITOR_AIRSPACE_RANGE_M": str(RANGE),
    }
    speed, t_a, t_b, kill_at, seconds = 25.0, 4.0, 10.0, 4.5, 14.0
    common = dict(speed=speed, spread_m=10_000.0, certified=False, n_spread=5)
    a = make_traffic(FRAME, t_meet=t_a, prefix="a", seed=1, border_edges=range(0, 3), **common)  # type: ignore[arg-type]
    b = make_traffic(FRAME, t_meet=t_b, prefix="b", seed=2, border_edges=range(3, 6), **common)  # type: ignore[arg-type]
    procs: dict[str, subprocess.Popen[bytes]] = {}
    mon = ["--registry-url", url, "--connect", endpoint, "--mode", "client", "--period", "0.1", "--dev"]
    try:
        procs["router"] = _start([UTM, "router", "--listen", endpoint, "--for", "60"], env, tmp_path / "router.log")
        _wait_listening(int(endpoint.rsplit(":", 1)[1]), procs["router"])
        procs["one"] = _start([UTM, "monitor", *mon, "--airspace", "one", "--for", "40"], env, tmp_path / "one.log")
        for w in ("w1", "w2"):
            procs[w] = _start(
                [UTM, "monitor", *mon, "--airspace", "tiled", "--worker", w, "--for", "40"], env, tmp_path / f"{w}.log"
            )
        regions = airspace_regions(FRAME, RANGE)
        scope2 = TileScope("w2", "tiled", FRAME, regions, 200.0)
        scope2.update({"w1", "w2"})
        with open_session(build_config(connect=[endpoint], mode="client")) as session:
            bus = ZenohBus(session)
            got_one = bus.subscribe(keys.alerts_all("one"))
            got_tiled = bus.subscribe(keys.alerts_all("tiled"))
            pubs: dict[str, object] = {}

            def pub(key: str) -> object:
                if key not in pubs:
                    pubs[key] = bus.publisher(key)
                return pubs[key]

            # ready when the single monitor and each worker's regions have subscribers: probe one tile of each
            probes = [keys.batch_key("one", "op-tiles", "fleet")]
            owned = {w: next(r for r in regions if rendezvous_owner(r, ["w1", "w2"]) == w) for w in ("w1", "w2")}
            for r in owned.values():
                probes.append(keys.batch_key_v3("tiled", "op-tiles", str(h3.cell_to_center_child(r, 8)), "fleet"))
            for key in probes:
                assert wait_for_subscribers(pub(key), 90.0), f"nobody subscribed to {key}"  # type: ignore[arg-type]
            # both workers' tokens, then two cycles' worth for each to apply the live set (a settle, not a check)
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                tokens = {
                    str(r.ok.key_expr).rsplit("/", 1)[-1]
                    for r in session.liveliness().get(keys.workers_all("tiled"))
                    if r.ok
                }
                if tokens == {"w1", "w2"}:
                    break
                time.sleep(0.2)
            assert tokens == {"w1", "w2"}, tokens
            time.sleep(1.5)
            t0 = time.monotonic()
            t0_ns = time.time_ns()
            killed_ns = 0
            for k in range(int(seconds / 0.1)):
                t = k * 0.1
                if killed_ns == 0 and t >= kill_at:
                    procs["w2"].send_signal(signal.SIGKILL)
                    killed_ns = time.time_ns()
                send = time.time_ns()
                states = a.states(t, k, send) + b.states(t, k, send)
                for key, payload in publications("one", "tiled", states):
                    pub(key).put(payload)  # type: ignore[attr-defined]
                time.sleep(max(0.0, t0 + t + 0.1 - time.monotonic()))
            time.sleep(2.5)  # the last clears: exit threshold plus min_dwell
            one = [decode_alert(s.payload) for s in got_one.drain()]
            tiled = [decode_alert(s.payload) for s in got_tiled.drain()]
        assert one and tiled
        assert procs["w1"].poll() is None, (tmp_path / "w1.log").read_text()
        for name in ("one", "w1"):
            assert "Traceback" not in (tmp_path / f"{name}.log").read_text()

        def seq(alerts: list, pair: tuple[str, str | None]) -> list[str]:  # type: ignore[type-arg]
            return [
                x.kind for x in sorted(alerts, key=lambda x: x.eval_time_ns) if (x.ownship_id, x.obstacle_id) == pair
            ]

        pairs_b = {(x.ownship_id, x.obstacle_id) for x in one if x.ownship_id.startswith("b")}
        pairs_a = {(x.ownship_id, x.obstacle_id) for x in one if x.ownship_id.startswith("a")}
        assert len(pairs_a) >= 10 and len(pairs_b) >= 10
        # phase B, after the takeover: w1 alone, exactly the single monitor's alerts
        for pair in pairs_b:
            assert seq(tiled, pair) == seq(one, pair), pair
        # phase A: entries before the kill are the single monitor's, each once
        entered = [x for x in tiled if x.ownship_id.startswith("a") and x.eval_time_ns < killed_ns]
        assert sorted((x.ownship_id, x.obstacle_id) for x in entered) == sorted(pairs_a)
        # w2's open conflicts: announced again by w1 after the kill, within 2 s, and cleared in the end
        ids, pos, _ = a.positions(kill_at)
        where = dict(zip(ids, pos, strict=True))
        lost = {p for p in pairs_a if scope2.owns(where[p[0]])}
        assert len(lost) >= 2, "w2 held open conflicts when it was killed"
        gaps = []
        for pair in lost:
            after = [x for x in tiled if (x.ownship_id, x.obstacle_id) == pair and x.eval_time_ns >= killed_ns]
            assert after, f"{pair} was not announced again after the kill"
            first = min(after, key=lambda x: x.eval_time_ns)
            assert first.kind == "uncertified"
            gaps.append((first.eval_time_ns - killed_ns) * 1e-9)
            assert seq(tiled, pair)[-1] == "clear"
        print(f"takeover gaps after SIGKILL (s): max {max(gaps):.2f}, {sorted(round(g, 2) for g in gaps)}")
        assert max(gaps) < 2.0, gaps
        assert t0_ns < killed_ns
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
        while _LOGS:
            _LOGS.pop().close()  # type: ignore[attr-defined]
