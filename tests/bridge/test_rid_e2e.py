"""End to end over loopback, four processes: a USS serving F3411 ``/uss/flights`` (``tests/bridge/rid_uss.py``),
``utm bridge rid`` polling it over real HTTP and publishing on Zenoh, a Zenoh listener validating every
payload against the files in ``schemas/`` (``tests/bridge/zenoh_listener.py``), and this test."""

from __future__ import annotations

import datetime as dt
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tests.transport.loopback import free_port
from utm.bridge.publish import StatePublisher
from utm.bridge.rid_source import read_recording, run_bridge
from utm.registry import links, operators, vehicles
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.transport import InMemoryBus

ROOT = Path(__file__).resolve().parents[2]
ZURICH = Path(__file__).parent / "data" / "interuss" / "zurich.json"
TOKEN = "test-token-rid"


CIRCLE_ID = "rid-b238e812-7282-49c4-8567-f15da4815430"


def _registry_url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'registry.sqlite3'}"


def _registry(tmp_path: Path) -> str:
    """A migrated SQLite registry where the Zurich circle flight is a registered UAV (the U-turn is not)."""
    url = _registry_url(tmp_path)
    engine = create_engine_for(url)
    upgrade_to_head(engine)
    with unit_of_work(session_factory(engine)) as s:
        operators.create_operator(s, id="rid-uss", name="RID USS")
        vehicles.create_vehicle(s, id=CIRCLE_ID, operator_id="rid-uss", kind="uav", r_m=1, l=2, v_m=10, b=3, v_b=1)
    engine.dispose()
    return url


def _ns(ts: str) -> int:
    return int(dt.datetime.fromisoformat(ts).timestamp()) * 1_000_000_000


def _start(args: list[str], **kw: object) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw
    )  # type: ignore[call-overload]


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.kill()  # our own child, by pid
    proc.communicate(timeout=10)  # reaps it and closes its pipes


@pytest.mark.integration
@pytest.mark.parametrize("live", [True, False], ids=["live-uss-http", "recording-batches"])
def test_rid_bridge_onto_zenoh_every_payload_schema_valid(live: bool, tmp_path: Path) -> None:
    record = json.loads(ZURICH.read_text())["flights"]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    air, op = "rid-e2e", "rid-uss"
    schema, expected = ("vehicle_state.schema.json", 30) if live else ("state_batch.schema.json", 1)
    key = f"utm/v2/{air}/state/{op}/*" if live else f"utm/v2/{air}/batch/{op}/*"
    procs: list[subprocess.Popen[str]] = []
    try:
        listener = _start(["-m", "tests.bridge.zenoh_listener", endpoint, key, schema, str(expected), "60"])
        procs.append(listener)
        assert listener.stdout is not None and listener.stdout.readline().strip() == "ready"
        if live:
            uss = _start(["-m", "tests.bridge.rid_uss", TOKEN])
            procs.append(uss)
            assert uss.stdout is not None
            port = int(uss.stdout.readline())
            src = [f"http://127.0.0.1:{port}/uss/flights", "--view", "47.36,8.48,47.38,8.51", "--interval", "0.05"]
            src += ["--record", str(tmp_path / "polls.jsonl"), "--registry", _registry(tmp_path)]
        else:
            src = [str(ZURICH), "--fleet", "interuss"]
        cmd = ["-m", "utm", "bridge", "rid", *src, "--operator", op, "--airspace", air, "--dev", "--mode", "peer"]
        cmd += ["--connect", endpoint, "--wait-subscribers", "15", "--no-progress"]
        bridge = _start(cmd, env=os.environ | {"UTM_RID_TOKEN": TOKEN})
        procs.append(bridge)
        out, _ = listener.communicate(timeout=90)
        if live:
            bridge.send_signal(signal.SIGINT)  # Ctrl-C: a clean stop with the summary
        _, summary = bridge.communicate(timeout=30)
    finally:
        for p in procs:
            _stop(p)
    assert bridge.returncode == 0, summary
    result = json.loads(out.strip().splitlines()[-1])
    assert result["invalid"] == []
    states = result["valid"] if live else [s for batch in result["valid"] for s in batch["states"]]
    assert len(states) == 30
    by_vehicle: dict[str, list[dict[str, object]]] = {}
    for s in states:
        by_vehicle.setdefault(str(s["vehicle_id"]), []).append(s)
    for flight in record:
        got = by_vehicle.pop("rid-" + flight["flight_details"]["id"])
        assert [s["seq"] for s in got] == list(range(len(flight["states"])))
        assert [s["send_time_ns"] for s in got] == [_ns(r["timestamp"]) for r in flight["states"]]
        assert [(s["lat"], s["lon"]) for s in got] == [
            (r["position"]["lat"], r["position"]["lng"]) for r in flight["states"]
        ]
    assert by_vehicle == {}  # the broken flight never went out
    assert "published 30 states of 2 vehicles" in summary
    if live:
        # each state served twice: the repeat is counted, not published; the failed polls are drops
        assert "response_http=1" in summary and "response_malformed=1" in summary
        assert "out_of_range=" in summary and "repeated=" in summary
        # the F3411 timestamp is the source's own: the bridge measures the delay from it (here years: 2022 data)
        assert "measured link (source_time" in summary and "utm/containment-95@" in summary
        assert all(k.startswith(f"utm/v2/{air}/state/{op}/rid-") for k in result["keys"])
        # --registry: the registered drone's link, measured at the bridge from the F3411 timestamps
        engine = create_engine_for(_registry_url(tmp_path))
        try:
            with session_factory(engine)() as s:
                rows, total = links.list_links(s, vehicle_id=CIRCLE_ID, origin="measured")
                assert total >= 1 and {(r.measured_by, r.delay_basis) for r in rows} == {("bridge", "source_time")}
        finally:
            engine.dispose()
        # --record kept every good response; replayed, it gives the same 30 states (and the broken flight's drops)
        pub = StatePublisher(InMemoryBus(), airspace=air, operator_id=op)
        run_bridge(read_recording(tmp_path / "polls.jsonl"), pub, threading.Event())
        assert pub.published == 30 and set(pub.dropped) == {"out_of_range"}
