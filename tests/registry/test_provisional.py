"""Provisional registration of crewed aircraft: the table, idempotence, bounds that only grow, and the migration."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import Engine, inspect, text
from sqlalchemy.orm import Session, sessionmaker

from tests.postgres import throwaway_engine
from tests.registry.data import BALLOON_B, DAY, HOUR, LINK_B, T0, seed_operator, seed_uav
from utm.errors import DomainError, NotFoundError
from utm.registry import links, vehicles
from utm.registry.certification import certify_pair
from utm.registry.db import alembic_config, create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.registry.models import Certificate, Vehicle
from utm.registry.provisional import (
    CREWED_TABLE,
    SPEED_MARGIN,
    UNKNOWN,
    crewed_obstacle_params,
    normalize_emitter_category,
    register_crewed,
)


def test_table_rows_and_the_rule_for_v_o() -> None:
    heli = crewed_obstacle_params("A7", 40.0)
    assert (heli.r_o, heli.v_o, heli.category) == (10.0, 90.0, "A7")  # slower than the category: its v_max
    fast = crewed_obstacle_params("A7", 100.0)
    assert fast.v_o == pytest.approx(SPEED_MARGIN * 100.0)  # faster than the table: what it does, with margin
    assert crewed_obstacle_params("a1", None).v_o == pytest.approx(250 * 1852 / 3600)  # 250 kt below FL100
    assert "A7" in heli.basis and "observed 40.0 m/s" in heli.basis and "utm/crewed-obstacles@1.0.0" in heli.basis
    # the unknown row is the worst of the table, so no category can do worse
    assert UNKNOWN.r_o == max(c.r_o for c in CREWED_TABLE.values())
    assert UNKNOWN.v_max == max(c.v_max for c in CREWED_TABLE.values())
    for code in (None, "A0", "B7", 0, 1, 13):
        p = crewed_obstacle_params(code, 10.0)
        assert (p.category, p.r_o, p.v_o) == (None, UNKNOWN.r_o, UNKNOWN.v_max)


def test_opensky_numbers_and_codes_normalise() -> None:
    assert normalize_emitter_category(8) == "A7"
    assert normalize_emitter_category(" b1 ") == "B1"
    assert crewed_obstacle_params(8, 0.0) == crewed_obstacle_params("A7", 0.0)


@pytest.mark.parametrize(
    ("category", "speed", "field"),
    [
        ("Z9", 10.0, "emitter_category"),
        ("A77", 10.0, "emitter_category"),
        (21, 10.0, "emitter_category"),
        (True, 10.0, "emitter_category"),
        ("C5", 10.0, "emitter_category"),  # a line obstacle is not a sphere
        ("A7", -1.0, "observed_speed_mps"),
        ("A7", float("nan"), "observed_speed_mps"),
        ("A7", "fast", "observed_speed_mps"),
    ],
)
def test_bad_input_is_refused_naming_the_field(category: object, speed: object, field: str) -> None:
    with pytest.raises(DomainError) as err:
        crewed_obstacle_params(category, speed)  # type: ignore[arg-type]
    assert err.value.field == field


def test_register_is_idempotent_and_marks_the_row_provisional(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s, "adsb")
        first = register_crewed(
            s, vehicle_id="icao-4b1a2c", operator_id="adsb", emitter_category="A7", observed_speed_mps=40.0, now=T0
        )
    assert (first.action, first.provisional, first.r_o, first.v_o) == ("created", True, 10.0, 90.0)
    with unit_of_work(factory) as s:
        again = register_crewed(
            s, vehicle_id="icao-4b1a2c", operator_id="adsb", emitter_category="A7", observed_speed_mps=40.0, now=T0
        )
        slower = register_crewed(
            s, vehicle_id="icao-4b1a2c", operator_id="adsb", emitter_category="A7", observed_speed_mps=5.0, now=T0
        )
    assert again.action == slower.action == "unchanged"
    with factory() as s:
        row = s.get(Vehicle, "icao-4b1a2c")
        assert row is not None
        assert (row.kind, row.provisional, row.version, row.r_o, row.v_o) == ("obstacle", True, 1, 10.0, 90.0)
        assert row.provisional_basis is not None and "A7" in row.provisional_basis


def test_a_faster_sighting_raises_v_o_and_supersedes_its_certificates(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s, "op1")
        seed_operator(s, "adsb")
        seed_uav(s, "drone")
        register_crewed(
            s, vehicle_id="icao-4b1a2c", operator_id="adsb", emitter_category="A7", observed_speed_mps=40.0, now=T0
        )
        links.declare_link(s, vehicle_id="icao-4b1a2c", source="test", now=T0, **LINK_B)
        cert = certify_pair(s, ownship_id="drone", obstacle_id="icao-4b1a2c", issued_by="k", validity=DAY, now=T0)
    with unit_of_work(factory) as s:
        up = register_crewed(
            s, vehicle_id="icao-4b1a2c", operator_id="adsb", emitter_category="A7", observed_speed_mps=100.0,
            now=T0 + HOUR,
        )  # fmt: skip
        # a later sighting under another category keeps the larger of each bound
        mixed = register_crewed(
            s, vehicle_id="icao-4b1a2c", operator_id="adsb", emitter_category="A3", observed_speed_mps=None,
            now=T0 + HOUR,
        )  # fmt: skip
        faster = register_crewed(
            s, vehicle_id="icao-4b1a2c", operator_id="adsb", emitter_category="A7", observed_speed_mps=110.0,
            now=T0 + HOUR,
        )  # fmt: skip
    assert (faster.action, faster.r_o, faster.v_o) == ("raised", 30.0, pytest.approx(137.5))
    assert (up.action, up.v_o) == ("raised", pytest.approx(125.0))
    assert (mixed.action, mixed.r_o, mixed.v_o) == ("raised", 30.0, pytest.approx(250 * 1852 / 3600))
    with factory() as s:
        old = s.get(Certificate, cert.id)
        assert old is not None and old.status == "superseded"
        row = s.get(Vehicle, "icao-4b1a2c")
        assert row is not None and row.version == 4
        assert row.provisional_basis is not None and "kept the larger" in row.provisional_basis


def test_an_operator_registered_or_deleted_vehicle_is_never_touched(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s, "op1")
        vehicles.create_vehicle(s, id="icao-aaaaaa", operator_id="op1", kind="obstacle", now=T0, **BALLOON_B)
        vehicles.create_vehicle(s, id="icao-bbbbbb", operator_id="op1", kind="obstacle", now=T0, **BALLOON_B)
        vehicles.delete_vehicle(s, vehicle_id="icao-bbbbbb", now=T0)
    with unit_of_work(factory) as s:
        kept = register_crewed(
            s, vehicle_id="icao-aaaaaa", operator_id="op1", emitter_category="A5", observed_speed_mps=200.0, now=T0
        )
        gone = register_crewed(
            s, vehicle_id="icao-bbbbbb", operator_id="op1", emitter_category="A5", observed_speed_mps=200.0, now=T0
        )
    assert (kept.action, kept.provisional, kept.v_o) == ("operator_registered", False, BALLOON_B["v_o"])
    assert gone.action == "deleted"
    with factory() as s:
        row = s.get(Vehicle, "icao-aaaaaa")
        assert row is not None and (row.version, row.v_o, row.provisional) == (1, BALLOON_B["v_o"], False)


def test_bad_input_writes_nothing(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s, "adsb")
    for kwargs, err in (
        ({"vehicle_id": "icao/4b", "operator_id": "adsb", "emitter_category": "A7"}, DomainError),
        ({"vehicle_id": "icao-4b", "operator_id": "nobody", "emitter_category": "A7"}, NotFoundError),
        ({"vehicle_id": "icao-4b", "operator_id": "adsb", "emitter_category": "Q1"}, DomainError),
    ):
        with pytest.raises(err), unit_of_work(factory) as s:
            register_crewed(s, observed_speed_mps=1.0, now=T0, **kwargs)  # type: ignore[arg-type]
    with factory() as s:
        assert s.query(Vehicle).count() == 0


def test_migration_0006_round_trip_on_sqlite(tmp_path: Path) -> None:
    engine: Engine = create_engine_for(f"sqlite:///{tmp_path / 'm.sqlite3'}")
    try:
        _round_trip(engine)
    finally:
        engine.dispose()


@pytest.mark.postgres
def test_migration_0006_round_trip_on_postgresql() -> None:
    with throwaway_engine("utm_test") as engine:
        _round_trip(engine)


def _round_trip(engine: Engine) -> None:
    from alembic import command

    command.upgrade(alembic_config(engine), "0005")
    factory = session_factory(engine)
    with engine.begin() as conn:  # a row written before 0006, the way 0005 knew it
        conn.execute(
            text("INSERT INTO operators (id, name, created_at) VALUES ('op1', 'o', '2026-05-01 12:00:00+00:00')")
        )
        conn.execute(
            text(
                "INSERT INTO vehicles (id, operator_id, kind, r_o, v_o, created_at, updated_at, version)"
                " VALUES ('b', 'op1', 'obstacle', 10, 5, '2026-05-01 12:00:00+00:00', '2026-05-01 12:00:00+00:00', 1)"
            )
        )
    upgrade_to_head(engine)
    cols = {c["name"] for c in inspect(engine).get_columns("vehicles")}
    assert {"provisional", "provisional_basis"} <= cols
    assert {"measured_by", "delay_basis", "loss_basis", "uncertainty_policy"} <= {
        c["name"] for c in inspect(engine).get_columns("link_statistics")
    }
    with factory() as s:
        old = s.get(Vehicle, "b")
        assert old is not None and old.provisional is False
    with unit_of_work(factory) as s:
        register_crewed(s, vehicle_id="icao-1", operator_id="op1", emitter_category="A1", observed_speed_mps=50, now=T0)
    with unit_of_work(factory) as s:  # rows that point at vehicles: a table rebuild would break them
        seed_uav(s, "drone")
        links.declare_link(s, vehicle_id="icao-1", source="t", now=T0, **LINK_B)
        certify_pair(s, ownship_id="drone", obstacle_id="icao-1", issued_by="k", validity=DAY, now=T0)
    command.downgrade(alembic_config(engine), "0005")
    assert "provisional" not in {c["name"] for c in inspect(engine).get_columns("vehicles")}
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM vehicles")).scalar() == 3  # rows stay
    upgrade_to_head(engine)
    with factory() as s:
        row = s.get(Vehicle, "icao-1")
        assert row is not None and row.provisional is False  # the mark went with the downgrade


def test_an_aircraft_first_seen_without_category_takes_its_row_when_the_category_arrives(
    factory: sessionmaker[Session],
) -> None:
    def reg(s: Session, category: str | None, speed: float) -> tuple[str, float | None, float | None]:
        r = register_crewed(
            s, vehicle_id="icao-393322", operator_id="adsb", emitter_category=category, observed_speed_mps=speed, now=T0
        )
        return r.action, r.r_o, r.v_o

    with unit_of_work(factory) as s:
        seed_operator(s, "adsb")
        seed_operator(s, "op1")
        seed_uav(s, "drone")
        # Mode S: positions first, the identification (category A3) a few seconds later
        assert reg(s, None, 82.3) == ("created", UNKNOWN.r_o, UNKNOWN.v_max)
        links.declare_link(s, vehicle_id="icao-393322", source="test", now=T0, **LINK_B)
        cert = certify_pair(s, ownship_id="drone", obstacle_id="icao-393322", issued_by="k", validity=DAY, now=T0)
        assert reg(s, "A3", 82.3) == ("refined", 30.0, pytest.approx(250 * 1852 / 3600))
        # "unknown" again is no news: the known row stays, and only a faster sighting raises v_o
        assert reg(s, None, 82.3)[0] == "unchanged"
        assert reg(s, None, 120.0) == ("raised", 30.0, pytest.approx(150.0))
        assert reg(s, "A3", 50.0)[0] == "unchanged"
    with factory() as s:
        old = s.get(Certificate, cert.id)
        assert old is not None and old.status == "superseded"  # built on the worst row; the new one is tighter
        row = s.get(Vehicle, "icao-393322")
        assert row is not None and row.provisional_basis is not None and "category A3" in row.provisional_basis
