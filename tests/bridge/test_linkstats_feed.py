"""Measured links into a real SQLite registry: by the reporter thread and at close; a failing registry is
counted and never stops the bridge."""

from __future__ import annotations

import time
from pathlib import Path

from tests.registry.data import T0
from utm.bridge.linkstats import LinkMeter
from utm.bridge.linkstats_feed import LinkStatsFeed
from utm.registry import links, operators, vehicles
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.registry.models import Vehicle

S = 1_000_000_000
T0_NS = int(T0.timestamp()) * S


def _registry(tmp_path: Path) -> str:
    url = f"sqlite:///{tmp_path / 'registry.sqlite3'}"
    engine = create_engine_for(url)
    upgrade_to_head(engine)
    with unit_of_work(session_factory(engine)) as s:
        operators.create_operator(s, id="adsb", name="ADS-B receivers", now=T0)
        vehicles.create_vehicle(s, id="icao-4b1a2c", operator_id="adsb", kind="obstacle", now=T0, r_o=10.0, v_o=90.0)
    engine.dispose()
    return url


def test_measured_links_are_written_by_the_reporter_and_at_close(tmp_path: Path) -> None:
    url = _registry(tmp_path)
    meter = LinkMeter()
    with LinkStatsFeed.open(url, source="utm bridge adsb", meter=meter, every_s=0.05) as feed:
        for k in range(4):
            meter.observe_state("icao-4b1a2c", T0_NS + k * S // 2)
            meter.observe_state("icao-unregistered", T0_NS + k * S // 2)
        deadline = time.monotonic() + 20.0
        while feed.links_written == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert feed.links_written >= 1  # the reporter wrote without being asked
    engine = create_engine_for(url)
    try:
        with session_factory(engine)() as s:
            rows, total = links.list_links(s, vehicle_id="icao-4b1a2c", origin="measured")
            assert total >= 2  # the reporter's, and the last one at close
            assert {(r.measured_by, r.delay_basis, r.samples) for r in rows} == {("bridge", "receive_time", 4)}
            assert s.get(Vehicle, "icao-unregistered") is None
    finally:
        engine.dispose()


def test_a_registry_that_fails_is_counted_and_never_raises(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'not-migrated.sqlite3'}"  # no tables: every write fails
    meter = LinkMeter()
    meter.observe_state("icao-4b1a2c", T0_NS)
    feed = LinkStatsFeed.open(url, source="utm bridge adsb", meter=meter, every_s=3600)
    assert feed.flush_links() == 0
    feed.close()  # its final flush fails too, quietly
    feed.close()  # idempotent
    assert feed.failures == 2
