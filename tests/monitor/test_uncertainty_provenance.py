"""A crewed aircraft registered provisionally, its link bounds from its own accuracy categories: the certificate
and every alert on it name the uncertainty policy; declared inputs keep the certificate they had."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from sqlalchemy.orm import Session, sessionmaker

from tests.monitor.conftest import BALLOON_B, ISSUED, LINK_B, UAV_B
from tests.monitor.test_service import AIR, SCHEMAS, Clock, make, state
from utm.errors import DomainError
from utm.monitor.registry_source import SqlRegistry
from utm.monitor.service import Monitor
from utm.registry import links, operators, vehicles
from utm.registry.certification import certify_pair, verify_certificate
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.registry.provisional import register_crewed
from utm.transport import InMemoryBus
from utm.transport.bus import PayloadPublisher, Subscription
from utm.wire import decode_alert, encode, keys
from utm.wire.uncertainty import POLICY_ID

HELI = "icao-4b1a2c"
YEARS = dt.timedelta(days=3650)


@pytest.fixture
def sessions(tmp_path: Path) -> sessionmaker[Session]:
    engine = create_engine_for(f"sqlite:///{tmp_path / 'registry.sqlite3'}")
    upgrade_to_head(engine)
    factory = session_factory(engine)
    with unit_of_work(factory) as s:
        operators.create_operator(s, id="op1", name="Operator 1", now=ISSUED)
        operators.create_operator(s, id="adsb", name="ADS-B receivers", now=ISSUED)
        vehicles.create_vehicle(s, id="uav-1", operator_id="op1", kind="uav", now=ISSUED, **UAV_B)
        vehicles.create_vehicle(s, id="balloon-1", operator_id="op1", kind="obstacle", now=ISSUED, **BALLOON_B)
        for vid in ("uav-1", "balloon-1"):
            links.declare_link(s, vehicle_id=vid, source="test", now=ISSUED, **LINK_B)
        register_crewed(
            s, vehicle_id=HELI, operator_id="adsb", emitter_category="A7", observed_speed_mps=30.0, now=ISSUED
        )
        # NACp 10 -> HA10m, NACv 2 -> SA3mps (the ADS-B bridge's mapping); ADS-B's 2 Hz airborne positions
        links.declare_link_from_accuracy(
            s, vehicle_id=HELI, accuracy_h="HA10m", speed_accuracy="SA3mps", T_s=0.5, tau_dm=1.0, theta_m=0.1,
            source="utm bridge adsb", now=ISSUED,
        )  # fmt: skip
    return factory


def test_the_certificate_names_the_policy_and_the_provisional_basis(sessions: sessionmaker[Session]) -> None:
    with unit_of_work(sessions) as s:
        heli = certify_pair(s, ownship_id="uav-1", obstacle_id=HELI, issued_by="k", validity=YEARS, now=ISSUED)
        balloon = certify_pair(
            s, ownship_id="uav-1", obstacle_id="balloon-1", issued_by="k", validity=YEARS, now=ISSUED
        )
        # the same figures again append nothing and supersede nothing
        again = links.declare_link_from_accuracy(
            s, vehicle_id=HELI, accuracy_h="HA10m", speed_accuracy="SA3mps", T_s=0.5, tau_dm=1.0, theta_m=0.1,
            source="utm bridge adsb", now=ISSUED + dt.timedelta(hours=1),
        )  # fmt: skip
        assert again.observed_at == ISSUED
        assert (heli.inputs["b_o"], heli.inputs["v_bo"], heli.inputs["v_o"]) == (10.0, 3.0, 90.0)
        assert heli.inputs["uncertainty_policy"] == POLICY_ID
        assert "utm/crewed-obstacles@1.0.0" in heli.inputs["obstacle_provisional"]
        assert verify_certificate(heli) and heli.status == "valid"
        # declared inputs: no policy, no provisional mark, the inputs a certificate always had
        assert "uncertainty_policy" not in balloon.inputs and "obstacle_provisional" not in balloon.inputs
        assert verify_certificate(balloon)


def test_an_unknown_category_declares_nothing(sessions: sessionmaker[Session]) -> None:
    for h, sp, field in (("HAUnknown", "SA3mps", "accuracy_h"), ("HA10m", None, "speed_accuracy")):
        with pytest.raises(DomainError) as err, unit_of_work(sessions) as s:
            links.declare_link_from_accuracy(
                s, vehicle_id=HELI, accuracy_h=h, speed_accuracy=sp, T_s=0.5, tau_dm=1.0, theta_m=0.1, source="t"
            )
        assert err.value.field == field
    with sessions() as s:
        assert links.list_links(s, vehicle_id=HELI)[1] == 1


def _monitored_flight(
    sessions: sessionmaker[Session], tmp_path: Path
) -> tuple[Clock, Subscription, dict[str, Any], Monitor, dict[str, PayloadPublisher]]:
    """uav-1 certified against the crewed HELI and the declared balloon-1; a started monitor on an in-memory bus."""
    with unit_of_work(sessions) as s:
        certify_pair(s, ownship_id="uav-1", obstacle_id=HELI, issued_by="k", validity=YEARS, now=ISSUED)
        certify_pair(s, ownship_id="uav-1", obstacle_id="balloon-1", issued_by="k", validity=YEARS, now=ISSUED)
    clock = Clock()
    bus = InMemoryBus(clock_ns=clock)
    out = bus.subscribe(keys.alerts_all(AIR))
    schema = json.loads((SCHEMAS / "alert.schema.json").read_text())
    mon = make(bus, SqlRegistry(sessions), clock, tmp_path)
    mon.start(thread=False)
    pubs = {
        "uav-1": bus.publisher(keys.state_key(AIR, "op1", "uav-1")),
        "balloon-1": bus.publisher(keys.state_key(AIR, "op1", "balloon-1")),
        HELI: bus.publisher(keys.state_key(AIR, "adsb", HELI)),
    }
    return clock, out, schema, mon, pubs


def test_alerts_on_such_a_certificate_carry_the_policy(sessions: sessionmaker[Session], tmp_path: Path) -> None:
    clock, out, schema, mon, pubs = _monitored_flight(sessions, tmp_path)
    alerts = []
    for k in range(10):
        clock.now += 100_000_000
        pubs["uav-1"].put(encode(state("uav-1", k, clock.now, 0.0)))
        pubs["balloon-1"].put(encode(state("balloon-1", k, clock.now, -20.0)))
        pubs[HELI].put(encode(state(HELI, k, clock.now, 30.0)))  # inside S + b + b_o = 25 + 13 m
        clock.now += 10_000_000
        mon.step()
        for sample in out.drain():
            jsonschema.validate(json.loads(sample.payload), schema)
            alerts.append(decode_alert(sample.payload))
    mon.stop()
    heli = [a for a in alerts if a.obstacle_id == HELI and a.certificate_id]
    balloon = [a for a in alerts if a.obstacle_id == "balloon-1" and a.certificate_id]
    assert heli and balloon
    assert any(a.kind == "violation" for a in heli)
    assert {a.uncertainty_policy for a in heli} == {POLICY_ID}
    assert {a.uncertainty_policy for a in balloon} == {None}


def test_a_looser_live_category_than_the_certificate_took_is_an_assumption_violation(
    sessions: sessionmaker[Session], tmp_path: Path
) -> None:
    import msgspec

    # the balloon's bounds were declared: its live categories are the operator's business, not checked
    clock, out, schema, mon, pubs = _monitored_flight(sessions, tmp_path)
    # the certificate took HA10m / SA3mps; NACp falls to HA30m for a while, then recovers; the balloon says HA1NM
    heli_h = ["HA10m"] * 10 + ["HA30m"] * 10 + ["HA10m"] * 10
    alerts = []
    for k, h in enumerate(heli_h):
        clock.now += 100_000_000
        pubs["uav-1"].put(encode(state("uav-1", k, clock.now, 0.0)))
        balloon = msgspec.structs.replace(state("balloon-1", k, clock.now, -300.0), accuracy_h="HA1NM")
        pubs["balloon-1"].put(encode(balloon))
        heli = msgspec.structs.replace(state(HELI, k, clock.now, 300.0), accuracy_h=h, speed_accuracy="SA3mps")
        pubs[HELI].put(encode(heli))
        clock.now += 10_000_000
        mon.step()
        for sample in out.drain():
            jsonschema.validate(json.loads(sample.payload), schema)
            alerts.append((k, decode_alert(sample.payload)))
    mon.stop()
    accuracy = [(k, a) for k, a in alerts if a.assumption == "accuracy"]
    assert accuracy, [(k, a.kind, a.assumption, a.detail) for k, a in alerts]
    k_on, first = accuracy[0]
    assert 10 <= k_on < 20 and first.kind == "assumption_violated" and first.obstacle_id == HELI
    assert (first.measured, first.certified, first.uncertainty_policy) == (30.0, 10.0, POLICY_ID)
    assert "under utm/containment-95@1.0.0" in first.detail
    cleared = [k for k, a in alerts if a.kind == "clear" and a.obstacle_id == HELI and k > k_on]
    assert cleared and cleared[0] >= 20  # cleared once it reported HA10m again
    assert not [a for _, a in alerts if a.obstacle_id == "balloon-1" and a.assumption == "accuracy"]
