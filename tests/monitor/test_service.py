"""The service layer over the in-memory bus twin and a real SQLite registry: payloads in, alerts out."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from tests import scrape
from utm.core import monitor_threshold, separation_core
from utm.monitor import MonitorConfig, MonitorEngine
from utm.monitor.registry_source import SqlRegistry, StaticRegistry
from utm.monitor.service import Monitor, ServiceConfig
from utm.registry import links
from utm.registry.db import unit_of_work
from utm.registry.models import Certificate
from utm.transport import InMemoryBus
from utm.wire import Rejection, StateBatch, VehicleState, decode_alert, encode, keys
from utm.wire.geodesy import EnuFrame

AIR = "test-air"
FRAME = EnuFrame(47.0, 8.0, 500.0)
SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"
T0 = 1_800_000_000_000_000_000
S = 1_000_000_000


class Clock:
    def __init__(self) -> None:
        self.now = T0

    def __call__(self) -> int:
        return self.now


def state(vid: str, seq: int, t: int, east: float, v_east: float = 0.0) -> VehicleState:
    lat, lon, alt = FRAME.to_geodetic(np.array([[east, 0.0, 100.0]]))
    return VehicleState(vid, seq, t, float(lat[0]), float(lon[0]), float(alt[0]), v_east, 0.0, 0.0)


def make(bus: InMemoryBus, registry: object, clock: Clock, tmp_path: Path, **cfg: object) -> Monitor:
    config = ServiceConfig(AIR, FRAME, link_check_s=0.5, link_record_s=1.0, state_file=tmp_path / "open.json", **cfg)  # type: ignore[arg-type]
    return Monitor(MonitorEngine(MonitorConfig(min_dwell_s=0.0)), bus, registry, config, clock_ns=clock)  # type: ignore[arg-type]


def test_payloads_in_schema_valid_alerts_out_and_links_recorded(
    registry_sessions: sessionmaker[Session], tmp_path: Path
) -> None:
    clock = Clock()
    bus = InMemoryBus(clock_ns=clock)
    out = bus.subscribe(keys.alerts_all(AIR))
    schema = json.loads((SCHEMAS / "alert.schema.json").read_text())
    mon = make(bus, SqlRegistry(registry_sessions), clock, tmp_path)
    mon.start(thread=False)
    pubs = {v: bus.publisher(keys.state_key(AIR, "op1", v)) for v in ("uav-1", "balloon-1")}
    received = []
    for k in range(40):
        clock.now = T0 + k * S // 10
        pubs["uav-1"].put(encode(state("uav-1", k, clock.now, 0.0)))
        pubs["balloon-1"].put(encode(state("balloon-1", k, clock.now, 60.0 - 1.5 * k, -5.0)))
        clock.now += S // 100
        mon.step()
        for sample in out.drain():
            jsonschema.validate(json.loads(sample.payload), schema)
            received.append(decode_alert(sample.payload))
    kinds = [a.kind for a in received]
    assert "violation" in kinds and kinds.index("advisory") < kinds.index("violation")
    v = next(a for a in received if a.kind == "violation")
    assert v.ownship_id == "uav-1" and v.obstacle_id == "balloon-1" and v.certificate_id
    assert v.radius is not None and v.e_o_norm is not None and v.e_o_norm < v.radius
    with unit_of_work(registry_sessions) as s:
        cert = s.get(Certificate, v.certificate_id)
        assert cert is not None
        r_s, r_v, v_o = cert.r_s, cert.r_v, cert.v_o
    assert v.r_s == r_s  # the certificate's radius, reported beside the threshold used
    # judged against Theorem A': S + b + b_o + v_m a_own + v_o a_o, both broadcasts 0.01 s old (case B: r_m 5,
    # r_o 10, b 3, b_o 1, v_m 10)
    S_core = float(separation_core(5.0, 10.0, r_v))
    expected = float(monitor_threshold(S_core, 3.0, 1.0, 10.0, 0.01, v_o, 0.01))
    assert abs(v.radius - expected) < 1e-9 and v_o == 5.0
    page, nxt = mon.alert_page(after=-1, limit=1000)
    assert [a for _, a in page] == received and nxt == len(received)
    assert [c.kind for c in mon.open_conflicts()] == ["violation"]
    with unit_of_work(registry_sessions) as s:
        rows, total = links.list_links(s, vehicle_id="balloon-1", origin="measured")
        assert total >= 1 and rows[0].samples and rows[0].loss_rate == 0.0
        assert (rows[0].measured_by, rows[0].delay_basis, rows[0].loss_basis) == ("monitor", "send_time", "wire_seq")
    text = mon.metrics_text()
    assert scrape.sample(text, "utm_monitor_open_conflicts", kind="violation") == 1
    assert scrape.sample(text, "utm_monitor_cycle_seconds_count") == 40
    mon.stop()


def test_bad_payloads_are_counted_and_a_batch_is_salvaged(tmp_path: Path) -> None:
    from tests.monitor.helpers import uav
    from utm.monitor import RegistrySnapshot

    clock = Clock()
    bus = InMemoryBus(clock_ns=clock)
    mon = make(bus, StaticRegistry(RegistrySnapshot((uav("uav-1"),))), clock, tmp_path)
    refused = mon.rejections.attach("recorder")
    mon.start(thread=False)
    st = bus.publisher(keys.state_key(AIR, "op1", "uav-1"))
    st.put(b"{not json")
    st.put(b'{"vehicle_id": "uav-1"}')
    st.put(encode(state("uav-2", 0, T0, 0.0)))  # on another vehicle's key
    good = encode(StateBatch("fleet-a", [state("uav-1", 0, T0, 0.0), state("uav-3", 0, T0, 10.0)]))
    doc = json.loads(good)
    doc["states"].append({**doc["states"][0], "lat": 123.0})  # out of bounds: schema
    bus.publisher(keys.batch_key(AIR, "op1", "fleet-a")).put(json.dumps(doc).encode())
    clock.now = T0 + S // 100
    mon.step()
    c = mon.engine.counters
    assert c["malformed"] == 1 and c["schema"] == 2 and c["key_mismatch"] == 1 and c["accepted"] == 2
    text = mon.metrics_text()
    assert scrape.sample(text, "utm_monitor_rejections_total", kind="malformed") == 1
    first = refused.drain()[0]  # what the audit recorder gets: where, why, how big
    assert (first.reason_kind, first.key, first.payload_size) == ("malformed", keys.state_key(AIR, "op1", "uav-1"), 9)
    assert scrape.sample(text, "utm_monitor_rejections_total", kind="unknown_vehicle") == 1
    mon.stop()


def test_restart_reannounces_or_clears_what_was_open(registry_sessions: sessionmaker[Session], tmp_path: Path) -> None:
    clock = Clock()
    bus = InMemoryBus(clock_ns=clock)
    reg = SqlRegistry(registry_sessions)
    first = make(bus, reg, clock, tmp_path)
    first.start(thread=False)
    pubs = {v: bus.publisher(keys.state_key(AIR, "op1", v)) for v in ("uav-1", "balloon-1")}
    pubs["uav-1"].put(encode(state("uav-1", 0, clock.now, 0.0)))
    pubs["balloon-1"].put(encode(state("balloon-1", 0, clock.now, 10.0)))
    clock.now += S // 100
    assert [a.kind for a in first.step()] == ["violation"]
    first.stop()
    assert json.loads((tmp_path / "open.json").read_text())["open"][0]["kind"] == "violation"

    # the conflict ended while no monitor ran: the new one says so after the grace period
    second = make(bus, reg, clock, tmp_path, restart_grace_s=2.0)
    second.start(thread=False)
    out = []
    for k in range(1, 30):
        clock.now = T0 + k * S // 10
        pubs["uav-1"].put(encode(state("uav-1", k, clock.now, 0.0)))
        pubs["balloon-1"].put(encode(state("balloon-1", k, clock.now, 500.0)))
        out += second.step()
    (clear,) = [a for a in out if a.kind == "clear"]
    assert clear.ownship_id == "uav-1" and "restart" in clear.detail
    second.stop()


def test_slow_consumer_drops_are_counted_not_blocking(tmp_path: Path) -> None:
    from tests.monitor.helpers import uav
    from utm.monitor import RegistrySnapshot

    clock = Clock()
    bus = InMemoryBus(clock_ns=clock)
    mon = make(bus, StaticRegistry(RegistrySnapshot((uav("uav-1"),))), clock, tmp_path)
    feed = mon.rejections.attach("slow", capacity=2)
    mon.start(thread=False)
    pub = bus.publisher(keys.state_key(AIR, "op1", "uav-1"))
    for k in range(5):
        pub.put(b"not json %d" % k)
    clock.now = T0 + S
    mon.step()
    assert len(feed) == 2 and feed.dropped == 3
    assert [r.reason_kind for r in feed.drain()] == ["malformed", "malformed"]
    assert scrape.sample(mon.metrics_text(), "utm_monitor_feed_dropped_total", kind="rejections:slow") == 3
    mon.stop()


def test_a_transfer_in_the_registry_takes_effect_at_the_next_reload_without_restart(
    registry_sessions: sessionmaker[Session], tmp_path: Path
) -> None:
    """The registry moves balloon-1 from op1 to op2: the running monitor follows at its next reload."""
    from utm.registry import operators, vehicles

    clock = Clock()
    bus = InMemoryBus(clock_ns=clock)
    alerts = bus.subscribe(keys.alerts_all(AIR))
    mon = make(bus, SqlRegistry(registry_sessions), clock, tmp_path, reload_s=1.0)
    rejected: list[Rejection] = []
    feed = mon.rejections.attach("test", 10_000)
    mon.start(thread=False)
    own = bus.publisher(keys.state_key(AIR, "op1", "uav-1"))

    def fly(seq: int, operator: str) -> None:
        clock.now = T0 + seq * S // 10
        own.put(encode(state("uav-1", seq, clock.now, 0.0)))
        bus.publisher(keys.state_key(AIR, operator, "balloon-1")).put(encode(state("balloon-1", seq, clock.now, 12.0)))
        clock.now += S // 50
        mon.step()
        rejected.extend(feed.drain())

    fly(0, "op1")
    fly(1, "op2")  # not yet op2's: refused
    assert [(r.reason_kind, r.key) for r in rejected] == [("foreign_operator", keys.state_key(AIR, "op2", "balloon-1"))]
    with unit_of_work(registry_sessions) as s:
        operators.create_operator(s, id="op2", name="Operator 2")
        vehicles.transfer_vehicle(s, vehicle_id="balloon-1", operator_id="op2")
    rejected.clear()
    for seq in range(2, 20):  # 1.8 s: the monitor reloads once a second
        fly(seq, "op2")
    assert mon.engine.operator_of("balloon-1") == "op2"
    row = mon.engine.tracks.index_of("balloon-1")
    assert row is not None and int(mon.engine.tracks.seq[row]) == 19  # op2's states are accepted now
    # until the reload (at most one reload period, 10 cycles) they were refused, and nothing else was
    assert {r.reason_kind for r in rejected} == {"foreign_operator"} and len(rejected) <= 10
    fly(20, "op1")  # and the old owner's key is refused from then on
    assert rejected[-1].reason_kind == "foreign_operator"
    assert rejected[-1].key == keys.state_key(AIR, "op1", "balloon-1")
    # the pair is judged again, on op1's alert key (uav-1 is still op1's)
    got = [r.key for r in alerts.drain()]
    assert got and all(k.startswith(f"utm/v2/{AIR}/alerts/op1/uav-1/") for k in got)
