"""The change feed and the monitor's incremental reads: after every kind of change, the same snapshot as a full read."""

from __future__ import annotations

import datetime as dt

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from utm.monitor.registry_source import SqlRegistry, ns_of
from utm.monitor.snapshot import RegistrySnapshot
from utm.registry import certificates, changes, links, vehicles
from utm.registry.certification import certify_fleet_bulk, certify_many, certify_pair
from utm.registry.db import unit_of_work
from utm.registry.models import Certificate, RegistryChange

from .data import DAY, HOUR, LINK_B, T0, seed_balloon, seed_operator, seed_uav


def _content(snap: RegistrySnapshot) -> tuple[object, object]:
    return (
        sorted(snap.vehicles, key=lambda v: v.vehicle_id),
        sorted(snap.certificates, key=lambda c: c.certificate_id),
    )


def test_incremental_reads_match_full_reads_through_every_kind_of_change(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_operator(s, "op2")
        for vid in ("u1", "u2", "u3", "u4"):
            seed_uav(s, vid)
        seed_balloon(s, "balloon")
        certify_fleet_bulk(s, vehicle_ids=["u1", "u2", "u3", "balloon"], issued_by="k", validity=DAY, now=T0)
    inc = SqlRegistry(factory)
    full = SqlRegistry(factory, incremental=False)
    now = [T0 + HOUR]

    def check(what: str) -> None:
        t = ns_of(now[0])
        a, b = inc.load(t), full.load(t)
        assert _content(a) == _content(b), what

    check("first load")
    assert (inc.full_loads, inc.incremental_loads) == (1, 0)
    first = inc.load(ns_of(now[0]))
    assert inc.load(ns_of(now[0])) is first  # nothing changed: the same snapshot object, nothing rebuilt

    steps = [
        ("parameter change supersedes", lambda s: vehicles.update_vehicle(s, vehicle_id="u2", changes={"v_m": 12.0})),
        (
            "new declared link",
            lambda s: links.declare_link(s, vehicle_id="u3", source="t", **{**LINK_B, "tau_dm": 0.5}),
        ),
        ("one pair", lambda s: certify_pair(s, ownship_id="u2", obstacle_id="u4", issued_by="k", validity=DAY)),
        ("both directions", lambda s: certify_many(s, pairs=[("u1", "u4"), ("u4", "u1")], issued_by="k", validity=DAY)),
        (
            "revocation",
            lambda s: certificates.revoke_certificate(
                s,
                certificate_id=s.scalars(select(Certificate.id).where(Certificate.status == "valid")).first(),
                reason="test",
                revoked_by="k",
            ),
        ),
        ("transfer", lambda s: vehicles.transfer_vehicle(s, vehicle_id="u4", operator_id="op2")),
        ("fleet", lambda s: certify_fleet_bulk(s, vehicle_ids=["u1", "u2", "u4"], issued_by="k", validity=HOUR)),
        ("deletion", lambda s: vehicles.delete_vehicle(s, vehicle_id="u3")),
        ("new vehicle", lambda s: seed_uav(s, "u5")),
    ]
    for what, step in steps:
        with unit_of_work(factory) as s:
            step(s)
        check(what)
    # expiry: the fleet above was issued for an hour
    now[0] = dt.datetime.now(dt.UTC) + 2 * HOUR
    check("expiry")
    assert inc.full_loads == 1 and inc.incremental_loads == len(steps) + 3


def test_measured_links_and_rolled_back_writes_leave_no_feed_rows(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "u1")
    with unit_of_work(factory) as s:
        v0 = changes.head(s)
    assert v0 > 0
    with unit_of_work(factory) as s:
        links.record_measured_link(s, vehicle_id="u1", source="monitor", observed_at=T0, samples=10, loss_rate=0.1)
    with pytest.raises(RuntimeError), unit_of_work(factory) as s:
        vehicles.update_vehicle(s, vehicle_id="u1", changes={"v_m": 11.0})
        raise RuntimeError("roll back")
    with unit_of_work(factory) as s:
        assert changes.head(s) == v0
        feed = changes.since(s, 0)
        assert feed is not None and feed.vehicles == {"u1"} and feed.version == v0


@pytest.mark.postgres_only
def test_feed_versions_follow_commit_order(factory: sessionmaker[Session], backend: str) -> None:
    """A long transaction that started first but commits last gets the higher version (the advisory lock)."""
    with unit_of_work(factory) as s:
        seed_operator(s)
        for vid in ("u1", "u2", "u3"):
            seed_uav(s, vid)
    with unit_of_work(factory) as s:
        start = changes.head(s)
    long = factory()
    try:
        certify_pair(long, ownship_id="u1", obstacle_id="u2", issued_by="k", validity=DAY)
        long.flush()
        with unit_of_work(factory) as s:
            vehicles.update_vehicle(s, vehicle_id="u3", changes={"v_m": 11.0})
        with unit_of_work(factory) as s:
            short = changes.since(s, start)
        assert short is not None and short.vehicles == {"u3"} and not short.certificates
        long.commit()
    finally:
        long.close()
    with unit_of_work(factory) as s:
        later = changes.since(s, short.version)
        assert later is not None and later.certificates == {"u1", "u2"} and later.version > short.version
        assert s.scalar(select(func.count()).select_from(RegistryChange)) > 0
