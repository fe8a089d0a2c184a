"""A bridge feeding monitor workers: ``utm bridge adsb --tiled`` in its own process, two workers over real Zenoh.

The recording is 8 s of the real CDG climb-out (``tests/bridge/real_flight.py``) around the moment the
A320 crosses from one H3 region into the next, replayed in real time (``--realtime --retime``) on key
space v3.  A Zenoh router runs in this process on loopback; two :class:`~utm.monitor.service.Monitor`
workers (each its own session, its own liveliness token) split the regions by rendezvous hashing so
that the two regions of the flight have different owners.  Each worker must hear the aircraft, on the
tiled keys of the regions and halo tiles it subscribed to, and accept every state it got.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time
from itertools import combinations
from pathlib import Path

import h3
import pytest

from tests.bridge import real_flight
from tests.transport.loopback import free_port
from utm.monitor import MonitorConfig, MonitorEngine, RegistrySnapshot
from utm.monitor.registry_source import StaticRegistry
from utm.monitor.service import Monitor, ServiceConfig
from utm.monitor.workers import LiveWorkers, TileScope, airspace_regions, rendezvous_owner
from utm.transport import ZenohBus, build_config, open_session
from utm.wire import keys
from utm.wire.geodesy import EnuFrame
from utm.wire.tiles import region_of

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
AIR = "bridge-tiles"
OPERATOR = "adsb-rx"
VEHICLE = f"icao-{real_flight.ICAO}"
CROSSING_S = 164.5
"""Seconds after the first airborne position when the flight leaves region 851fb42bfffffff for 851fb477fffffff."""


def _flight_regions(frames: list[dict[str, object]]) -> list[str]:
    out: list[str] = []
    for r in frames:
        if r.get("latitude") is not None:
            reg = region_of(str(h3.latlng_to_cell(r["latitude"], r["longitude"], 8)))
            if reg not in out:
                out.append(reg)
    return out


def test_a_tiled_adsb_bridge_feeds_the_two_workers_owning_its_regions(tmp_path: Path) -> None:
    frames = real_flight.window(8.0, after_takeoff_s=CROSSING_S - 4.0)
    flight = _flight_regions(frames)
    assert len(flight) == 2, flight  # the window crosses one region border
    last = next(r for r in reversed(frames) if r.get("latitude") is not None)
    frame = EnuFrame(float(last["latitude"]), float(last["longitude"]), 0.0)  # type: ignore[arg-type]
    regions = airspace_regions(frame, 20_000.0)
    ids = next(
        pair
        for pair in combinations([f"w{i}" for i in range(1, 30)], 2)
        if len({rendezvous_owner(r, pair) for r in flight}) == 2
    )
    recording = tmp_path / "crossing.jsonl"
    recording.write_text("\n".join(real_flight.json_lines(frames)) + "\n", encoding="utf-8")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    workers: dict[str, Monitor] = {}
    feeds = {}
    rejected = {}
    proc: subprocess.Popen[bytes] | None = None
    with open_session(build_config(mode="router", listen=[endpoint])), contextlib.ExitStack() as stack:
        sessions = [stack.enter_context(open_session(build_config(mode="client", connect=[endpoint]))) for _ in ids]
        try:
            for wid, session in zip(ids, sessions, strict=True):
                scope = TileScope(wid, AIR, frame, regions, 300.0)
                mon = Monitor(
                    MonitorEngine(MonitorConfig()),
                    ZenohBus(session),
                    StaticRegistry(RegistrySnapshot()),
                    ServiceConfig(AIR, frame, period_s=0.1, reload_s=3600),
                    tiles=scope,
                    live=LiveWorkers(session, AIR, wid),
                    interaction_distance_m=300.0,
                )
                feeds[wid] = mon.samples.attach("test")
                rejected[wid] = mon.rejections.attach("test")
                mon.start()
                workers[wid] = mon
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and any(len(m.tiles.live) < 2 for m in workers.values()):  # type: ignore[union-attr]
                time.sleep(0.05)
            assert all(m.tiles.live == frozenset(ids) for m in workers.values())  # type: ignore[union-attr]
            cmd = [
                sys.executable, "-m", "utm", "bridge", "adsb", "--recording", str(recording), "--realtime",
                "--retime", "--tiled", "--dev", "--mode", "client", "--connect", endpoint, "--airspace", AIR,
                "--operator", OPERATOR, "--wait-subscribers", "20", "--no-progress",
            ]  # fmt: skip
            proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            _, err = proc.communicate(timeout=60)
            assert proc.returncode == 0, err.decode()
            time.sleep(0.5)  # the last states into a cycle
        finally:
            if proc is not None and proc.poll() is None:
                proc.kill()  # our own child, by pid
                proc.wait(timeout=10)
            for mon in workers.values():
                mon.stop()
                assert mon.live is not None
                mon.live.close()  # type: ignore[attr-defined]
    published = int(err.decode().split("published ", 1)[1].split(" ", 1)[0])
    assert published >= 5
    heard: dict[str, list[str]] = {
        wid: [r.key for batch in feed.drain() for r in batch.received] for wid, feed in feeds.items()
    }
    for wid, mon in workers.items():
        got = heard[wid]
        owned = {r for r in flight if rendezvous_owner(r, ids) == wid}
        assert got, f"worker {wid} heard nothing"
        for key in got:
            region, tile, _vehicle = key.split("/")[-3:]
            assert key == keys.state_key_v3(AIR, OPERATOR, tile, VEHICLE) and region_of(tile) == region
            assert region in owned or tile in mon.tiles.halo  # type: ignore[union-attr]
        assert any(k.split("/")[-3] in owned for k in got), f"{wid} heard nothing of its own region"
        assert rejected[wid].drain() == []
        assert mon.engine.tracks.index_of(VEHICLE) is not None
    # every state reached the owner of its region, once (and the neighbour too where in its halo)
    owned_heard = sum(sum(1 for k in heard[w] if rendezvous_owner(k.split("/")[-3], ids) == w) for w in ids)
    assert owned_heard == published
