"""Thousands of malformed and hostile payloads mixed into a valid scenario leave its alerts unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tests.monitor.helpers import certify, obstacle, uav
from tests.monitor.test_service import AIR, FRAME, Clock, state
from utm.monitor import MonitorConfig, MonitorEngine, RegistrySnapshot
from utm.monitor.ingest import REJECTION_KINDS
from utm.monitor.registry_source import StaticRegistry
from utm.monitor.service import Monitor, ServiceConfig
from utm.transport import InMemoryBus
from utm.wire import Alert, StateBatch, VehicleState, encode, keys

S = 1_000_000_000
VS = (uav("u1", l=5.0), uav("u2", l=2.0), obstacle("b1"))
CERTS = tuple(certify(VS, a, b) for a, b in (("u1", "u2"), ("u2", "u1"), ("u1", "b1"), ("u2", "b1")))
CYCLES = 80


def valid_states(k: int, t: int) -> list[VehicleState]:
    """u1 flies east through u2 (hovering) and the balloon drifts west across both."""
    return [
        state("u1", k, t, -60.0 + 1.5 * k, 15.0),
        state("u2", k, t, 0.0),
        state("b1", k, t, 80.0 - 1.2 * k, -12.0),
    ]


def hostile(rng: np.random.Generator, k: int, t: int, sent: list[list[VehicleState]]) -> list[tuple[str, bytes]]:
    """About 60 bad payloads per cycle, of every kind the monitor must refuse."""
    out: list[tuple[str, bytes]] = []
    sk = keys.state_key
    for _ in range(12):
        out.append((sk(AIR, "op", "u1"), rng.bytes(int(rng.integers(1, 200)))))  # random bytes
    out.append((sk(AIR, "op", "u1"), b" " * 200_000))  # larger than max_payload_bytes
    good = json.loads(encode(valid_states(k, t)[0]))
    for _ in range(4):
        text = json.dumps(good)
        out.append((sk(AIR, "op", "u1"), text[: int(rng.integers(1, len(text)))].encode()))  # truncated
    for field in ("lat", "seq", "send_time_ns"):
        out.append((sk(AIR, "op", "u1"), json.dumps({**good, field: "x"}).encode()))  # wrong type
        out.append((sk(AIR, "op", "u1"), json.dumps({kk: v for kk, v in good.items() if kk != field}).encode()))
    out.append((sk(AIR, "op", "u1"), json.dumps({**good, "extra": 1}).encode()))  # unknown field
    out.append((sk(AIR, "op", "u1"), json.dumps({**good, "lat": float("nan")}).encode()))  # NaN token
    out.append((sk(AIR, "op", "u1"), json.dumps(good).replace(str(good["lon"]), "1e999").encode()))  # overflow
    out.append((sk(AIR, "op", "u1"), b"[" * 10_000))  # deep nesting
    out.append((sk(AIR, "op", "u2"), encode(valid_states(k, t)[0])))  # u1's state on u2's key
    # far outside the airspace, in the future, or an unknown vehicle far away
    lat, lon, alt = good["lat"], good["lon"], good["alt"]
    out.append((sk(AIR, "op", "u1"), encode(VehicleState("u1", k + 1, t, lat + 5.0, lon, alt, 0, 0, 0))))
    out.append((sk(AIR, "op", "u1"), encode(VehicleState("u1", k + 1, t + 3600 * S, lat, lon, alt, 0, 0, 0))))
    out.append((sk(AIR, "op", "ghost"), encode(VehicleState("ghost", k, t, lat + 0.05, lon, alt, 0, 0, 0))))
    # forged next sequence number with an old send time, duplicates and replays of genuine packets
    out.append((sk(AIR, "op", "u2"), encode(VehicleState("u2", k + 1, t - 5 * S, lat, lon, alt, 0, 0, 0))))
    for past in sent[-5:]:
        for st in past:
            out.append((sk(AIR, "op", st.vehicle_id), encode(st)))
    # a key outside the key space, and a batch of garbage
    out.append((f"utm/v2/{AIR}/state/op/u1/extra", encode(valid_states(k, t)[0])))
    out.append((keys.batch_key(AIR, "op", "evil"), b'{"fleet": "evil", "states": [1, 2, {"a": 3}]}'))
    rng.shuffle(out)  # type: ignore[arg-type]
    return out


def run(tmp_path: Path, with_hostile: bool) -> tuple[list[Alert], Monitor]:
    clock = Clock()
    bus = InMemoryBus(clock_ns=clock)
    cfg = ServiceConfig(AIR, FRAME, link_check_s=0.5, state_file=None, max_payload_bytes=100_000)
    engine = MonitorEngine(MonitorConfig(min_dwell_s=0.2, uncertified_proximity_m=60.0))
    mon = Monitor(engine, bus, StaticRegistry(RegistrySnapshot(VS, CERTS)), cfg, clock_ns=clock)
    mon.start(thread=False)
    rng = np.random.default_rng(5)
    sent: list[list[VehicleState]] = []
    alerts: list[Alert] = []
    start = clock.now
    for k in range(CYCLES):
        t = start + k * S // 10
        clock.now = t + S // 50
        states = valid_states(k, t)
        bad = hostile(rng, k, t, sent) if with_hostile else []
        half = len(bad) // 2
        for key, payload in bad[:half]:
            bus.publisher(key).put(payload)
        # u1 and u2 arrive on their own keys, the balloon inside a gateway batch with a bad state
        for st in states[:2]:
            bus.publisher(keys.state_key(AIR, "op", st.vehicle_id)).put(encode(st))
        batch = json.loads(encode(StateBatch("gw", [states[2]])))
        if with_hostile:
            batch["states"].append({**batch["states"][0], "lat": 500.0})
        bus.publisher(keys.batch_key(AIR, "op", "gw")).put(json.dumps(batch).encode())
        for key, payload in bad[half:]:
            bus.publisher(key).put(payload)
        sent.append(states)
        clock.now = t + S // 20
        alerts += mon.step()
    mon.stop()
    return alerts, mon


def test_hostile_inputs_do_not_change_the_valid_scenarios_alerts(tmp_path: Path) -> None:
    clean, _ = run(tmp_path, with_hostile=False)
    dirty, mon = run(tmp_path, with_hostile=True)
    kinds = {a.kind for a in clean}
    assert {"advisory", "violation", "clear"} <= kinds  # the scenario exercises the state machine
    without_ghost = [a for a in dirty if "ghost" not in (a.ownship_id, a.obstacle_id)]
    assert without_ghost == clean
    c = mon.engine.counters
    refused = sum(c[k] for k in REJECTION_KINDS if k != "reordered")  # a reordered packet still counts for links
    assert refused > 3500, refused
    for kind in (
        "malformed",
        "schema",
        "non_finite",
        "key_mismatch",
        "out_of_airspace",
        "future",
        "duplicate",
        "replayed",
    ):
        assert c[kind] > 0, kind
    assert c["unknown_vehicle"] == CYCLES  # the ghost is tracked and counted, far from everyone
