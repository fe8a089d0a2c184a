"""``utm bridge adsb --registry``: crewed aircraft seen on real ADS-B become provisional obstacles (D's
``register_crewed``), registered once and again only when what the bridge knows grows; a refusal or a
registry that is down is counted and never stops the states."""

from __future__ import annotations

import dataclasses
import gzip
import json
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from tests.bridge import real_flight
from utm.bridge.adsb import AdsbBridge, RawFrame, StateVector
from utm.bridge.adsb_registry import CrewedRegistrar
from utm.bridge.adsb_sources import traffic_records_events
from utm.bridge.publish import StatePublisher
from utm.bridge.samples import REGA_ZH, traffic_sample
from utm.registry import operators
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.registry.models import Vehicle
from utm.transport.bus import InMemoryBus


def _registry(tmp_path: Path, *, operator: str | None = "rega-feed") -> str:
    url = f"sqlite:///{tmp_path / 'utm.sqlite3'}"
    engine = create_engine_for(url)
    upgrade_to_head(engine)
    if operator is not None:
        with unit_of_work(session_factory(engine)) as s:
            operators.create_operator(s, id=operator, name="crewed traffic")
    engine.dispose()
    return url


def _row(url: str, vehicle_id: str) -> Vehicle | None:
    engine = create_engine_for(url)
    try:
        with Session(engine) as s:
            row = s.get(Vehicle, vehicle_id)
            if row is not None:
                s.expunge(row)
            return row
    finally:
        engine.dispose()


def _bridge(url: str, operator: str = "rega-feed") -> tuple[AdsbBridge, StatePublisher, CrewedRegistrar]:
    pub = StatePublisher(InMemoryBus(), airspace="test", operator_id=operator)
    registrar = CrewedRegistrar(url, operator_id=operator, publisher=pub)
    return AdsbBridge(pub, clock=lambda: 0.0, on_published=registrar), pub, registrar


def _rega() -> list[Any]:
    with gzip.open(traffic_sample(REGA_ZH), "rt") as f:
        return list(traffic_records_events(json.load(f)))


def test_rega_helicopter_is_registered_with_the_worst_row_until_its_category_arrives(tmp_path: Path) -> None:
    url = _registry(tmp_path)
    bridge, pub, registrar = _bridge(url)
    try:
        for ev in _rega():
            bridge.feed_event(ev)
        counters = pub.summary().counters
        assert pub.published == 339
        assert counters["registration_created"] == 1
        # re-registered only as it was seen faster (26 -> 51 m/s): a handful of calls, not one per state
        assert 1 <= counters.get("registration_unchanged", 0) <= 20
        row = _row(url, "icao-4b43ac")
        assert row is not None and row.provisional and row.kind == "obstacle" and row.operator_id == "rega-feed"
        assert (row.r_o, row.v_o) == (50.0, 155.0)  # no emitter category in the sample: the worst row
        # the category arrives (OpenSky 8 = A7 rotorcraft: 10 m, 90 m/s): the worst row it was registered
        # under gives way to its category's, once (register_crewed's "refined"; seen at most 51 m/s < 90)
        last: StateVector = _rega()[-1]
        bridge.feed_event(dataclasses.replace(last, t=last.t + 1.0, category=8))
        assert registrar.actions["icao-4b43ac"] == "refined"
        row = _row(url, "icao-4b43ac")
        assert row is not None and (row.r_o, row.v_o) == (10.0, 90.0)
    finally:
        registrar.close()


def test_the_a320_identifies_itself_with_no_category_so_the_worst_row(tmp_path: Path) -> None:
    """The real A320's identification messages (TC 4) all say category A0, "no information": it is registered
    with the table's worst row, as an aircraft that never identified itself would be."""
    url = _registry(tmp_path)
    bridge, pub, registrar = _bridge(url)
    try:
        first = real_flight.rows()[: real_flight.takeoff_index()]
        for r in [*first, *real_flight.window(60.0)]:
            bridge.feed(RawFrame(r["frame"].upper(), r["timestamp"]))
        assert pub.published > 0 and pub.summary().counters["identification"] > 0
        assert bridge._tracks[real_flight.ICAO].emitter_category == "A0"
        row = _row(url, "icao-393322")
        assert row is not None and row.provisional and (row.r_o, row.v_o) == (50.0, 155.0)
    finally:
        registrar.close()


def test_refusals_and_a_registry_that_is_down_are_counted_and_states_still_go_out(tmp_path: Path) -> None:
    url = _registry(tmp_path, operator=None)  # the bridge's operator does not exist: NotFoundError
    bridge, pub, registrar = _bridge(url)
    try:
        for ev in _rega()[:30]:
            bridge.feed_event(ev)
        assert pub.published == 30 and pub.summary().counters["registration_refused"] >= 1
        assert _row(url, "icao-4b43ac") is None
    finally:
        registrar.close()
    down = f"sqlite:///{tmp_path / 'no' / 'such' / 'dir' / 'utm.sqlite3'}"
    bridge, pub, registrar = _bridge(down)
    try:
        for ev in _rega()[:30]:
            bridge.feed_event(ev)
        assert pub.published == 30 and pub.summary().counters["registration_failed"] >= 1
    finally:
        registrar.close()
