"""Engines, migrations, time handling and the unit of work, on SQLite and PostgreSQL."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, select, text
from sqlalchemy.exc import StatementError
from sqlalchemy.orm import Session, sessionmaker

from utm.errors import ConflictError
from utm.registry.db import alembic_config, create_engine_for, unit_of_work, upgrade_to_head
from utm.registry.models import Base, Operator

T0 = dt.datetime(2026, 5, 1, 12, 0, tzinfo=dt.UTC)


def test_migrated_schema_matches_models(engine: Engine) -> None:
    with engine.connect() as conn:
        ctx = MigrationContext.configure(conn, opts={"compare_type": True, "compare_server_default": True})
        assert compare_metadata(ctx, Base.metadata) == []
        head = ScriptDirectory.from_config(alembic_config()).get_current_head()
        assert head is not None
        assert ctx.get_current_revision() == head


def test_upgrade_is_idempotent(engine: Engine) -> None:
    upgrade_to_head(engine)
    with engine.connect() as conn:
        assert MigrationContext.configure(conn).get_current_revision() is not None


def test_sqlite_engine_pragmas_and_parent_dir(tmp_path: Path) -> None:
    path = tmp_path / "a" / "b" / "utm.sqlite3"
    eng = create_engine_for(f"sqlite:///{path}")
    try:
        with eng.connect() as conn:
            assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
            assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
            assert conn.exec_driver_sql("PRAGMA synchronous").scalar() == 1  # NORMAL
            assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 5000
        assert path.parent.is_dir()
    finally:
        eng.dispose()


def test_upgrade_from_url_string(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'fresh.sqlite3'}"
    upgrade_to_head(url)
    eng = create_engine_for(url)
    try:
        with eng.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM vehicles")).scalar() == 0
    finally:
        eng.dispose()


def test_times_come_back_aware_utc(factory: sessionmaker[Session]) -> None:
    plus2 = dt.timezone(dt.timedelta(hours=2))
    with unit_of_work(factory) as s:
        s.add(Operator(id="op", name="Op", created_at=T0.astimezone(plus2)))
    with factory() as s:
        got = s.scalars(select(Operator)).one().created_at
    assert got == T0
    assert got.utcoffset() == dt.timedelta(0)


def test_naive_time_is_refused_and_nothing_written(factory: sessionmaker[Session]) -> None:
    with pytest.raises(StatementError, match="timezone-aware"), unit_of_work(factory) as s:
        s.add(Operator(id="op", name="Op", created_at=dt.datetime(2026, 1, 1)))
        s.flush()
    with factory() as s:
        assert s.scalars(select(Operator)).all() == []


def test_unit_of_work_commits_on_success(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        s.add(Operator(id="op", name="Op", created_at=T0))
    with factory() as s:
        assert s.get(Operator, "op") is not None


def test_unit_of_work_rolls_back_on_error(factory: sessionmaker[Session]) -> None:
    with pytest.raises(RuntimeError), unit_of_work(factory) as s:
        s.add(Operator(id="op", name="Op", created_at=T0))
        s.flush()
        raise RuntimeError("boom")
    with factory() as s:
        assert s.get(Operator, "op") is None


def test_integrity_error_becomes_conflict_and_nothing_is_written(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        s.add(Operator(id="op", name="Op", created_at=T0))
    with pytest.raises(ConflictError), unit_of_work(factory) as s:
        s.add(Operator(id="other", name="Other", created_at=T0))
        s.add(Operator(id="op", name="Duplicate", created_at=T0))
    with factory() as s:
        assert [o.id for o in s.scalars(select(Operator))] == ["op"]


@pytest.mark.parametrize(
    ("table", "values"),
    [
        ("vehicles", {"kind": "balloon"}),
        ("vehicles", {"kind": "uav", "l": 0.0}),
        ("vehicles", {"kind": "uav", "r_o": 1.0}),
        ("link_statistics", {"origin": "declared", "theta_m": 1.0}),
        ("link_statistics", {"origin": "declared", "T_s": 0.0}),
        ("link_statistics", {"origin": "declared", "v_bo": None}),
    ],
)
def test_the_database_itself_enforces_the_domain(
    factory: sessionmaker[Session], table: str, values: dict[str, object]
) -> None:
    """CHECK constraints back the repositories up even for writes that bypass them."""
    from sqlalchemy.exc import IntegrityError

    from utm.registry.models import LinkStatistics, Vehicle

    with unit_of_work(factory) as s:
        s.add(Operator(id="op", name="Op", created_at=T0))
        s.add(Vehicle(id="v", operator_id="op", kind="uav", created_at=T0, updated_at=T0))
    base: dict[str, object]
    if table == "vehicles":
        model: type[Base] = Vehicle
        base = {"id": "w", "operator_id": "op", "created_at": T0, "updated_at": T0, "version": 1}
    else:
        model = LinkStatistics
        base = {"vehicle_id": "v", "observed_at": T0, "created_at": T0, "source": "t"}
        base.update(T_s=0.1, tau_dm=0.0, theta_m=0.0, b_o=0.0, v_bo=0.0)
    with pytest.raises(IntegrityError), factory() as s:
        s.execute(model.__table__.insert().values(**{**base, **values}))  # type: ignore[attr-defined]
